/** Live fleet dashboard — placeholder until the dashboard lands (see frontend/README.md for
 * the contract). */
import type { ViewContext, Unmount } from "../context";

export function mountDashboard(el: HTMLElement, ctx: ViewContext): Unmount {
  el.innerHTML = "";
  const box = document.createElement("section");
  box.className = "dn-placeholder";
  const h = document.createElement("h2");
  h.textContent = `Fleet dashboard — ${ctx.mission.name}`;
  const p = document.createElement("p");
  p.textContent = "The live fleet dashboard is not built yet.";
  box.append(h, p);
  el.append(box);
  return () => {
    el.innerHTML = "";
  };
}
