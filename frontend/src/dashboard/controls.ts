/** The dashboard's map controls: the legend and the "Fleet" / "Mission" view buttons. */
import { L } from "../map";

export function addLegend(map: L.Map): void {
  const Legend = L.Control.extend({
    onAdd: () => {
      const div = L.DomUtil.create("div", "dn-legend");
      div.setAttribute("data-testid", "fleet-legend");
      div.innerHTML =
        '<span><i class="dn-key dn-key--drift"></i>drifting</span><span><i class="dn-key dn-key--actuate"></i>actuating</span>' +
        '<span><i class="dn-key dn-key--danger"></i>danger line</span><span><i class="dn-key dn-key--target"></i>target line</span>';
      return div;
    },
  });
  new Legend({ position: "topright" }).addTo(map);
}

/** "Fleet" and "Mission" buttons under the zoom control: fit the view to either. */
export function addViewButtons(map: L.Map, fit: { fleet: () => unknown; mission: () => unknown }): void {
  const Buttons = L.Control.extend({
    onAdd: () => {
      const div = L.DomUtil.create("div", "leaflet-bar dn-view-buttons");
      const button = (text: string, title: string, onClick: () => unknown) => {
        const b = L.DomUtil.create("button", "dn-view-button", div);
        b.type = "button";
        b.textContent = text;
        b.title = title;
        b.setAttribute("aria-label", title);
        L.DomEvent.on(b, "click", (e) => {
          L.DomEvent.stop(e);
          onClick();
        });
      };
      button("Fleet", "Show the whole fleet", fit.fleet);
      button("Mission", "Show the whole mission", fit.mission);
      L.DomEvent.disableClickPropagation(div);
      return div;
    },
  });
  new Buttons({ position: "topleft" }).addTo(map);
}
