import { h } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";

export function solveSection(_env: SectionEnv): Section {
  const el = h("section", null, h("h2", null, "solve"), h("p", null, "Not built yet."));
  return { title: "solve", el, show() {}, hide() {} };
}
