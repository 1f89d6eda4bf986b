import { h } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";

export function publishSection(_env: SectionEnv): Section {
  const el = h("section", null, h("h2", null, "publish"), h("p", null, "Not built yet."));
  return { title: "publish", el, show() {}, hide() {} };
}
