import { h } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";

export function simulateSection(_env: SectionEnv): Section {
  const el = h("section", null, h("h2", null, "simulate"), h("p", null, "Not built yet."));
  return { title: "simulate", el, show() {}, hide() {} };
}
