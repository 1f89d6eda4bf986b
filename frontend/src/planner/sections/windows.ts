import { h } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";

export function windowsSection(_env: SectionEnv): Section {
  const el = h("section", null, h("h2", null, "windows"), h("p", null, "Not built yet."));
  return { title: "windows", el, show() {}, hide() {} };
}
