import { h } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";

export function resultsSection(_env: SectionEnv): Section {
  const el = h("section", null, h("h2", null, "results"), h("p", null, "Not built yet."));
  return { title: "results", el, show() {}, hide() {} };
}
