/** The side panel's drifter list and detail, updated in place (rows are not rebuilt on every
 * fix, so a click or a hover is never lost to a redraw). */
import { clear, h } from "../ui/dom";
import { formatAge, formatBattery, formatClock, formatPercent, freshness, shortSha } from "./format";
import { isAlertKind } from "./alerts";
import type { DrifterState, Fix } from "./model";
import type { ManifestPolicy } from "./policy";

interface Row {
  tr: HTMLTableRowElement;
  name: HTMLElement;
  flag: HTMLElement;
  path: HTMLElement;
  mode: HTMLElement;
  age: HTMLElement;
  battery: HTMLElement;
}

const setText = (el: HTMLElement, text: string) => {
  if (el.textContent !== text) el.textContent = text;
};

export class DrifterList {
  readonly el: HTMLTableElement;
  private readonly body = h("tbody");
  private readonly rows = new Map<number, Row>();

  constructor(private readonly onSelect: (id: number) => void) {
    this.el = h(
      "table",
      { class: "dn-drifters", "data-testid": "drifter-list" },
      h("thead", null, h("tr", null, h("th", { scope: "col" }, "Name"), h("th", { scope: "col" }, "Path"), h("th", { scope: "col" }, "Mode"), h("th", { scope: "col" }, "Last fix"), h("th", { scope: "col" }, "Battery"))),
      this.body,
    );
  }

  update(drifters: readonly DrifterState[], selected: number | null, now: number, staleAfterS: number): void {
    const ids = new Set(drifters.map((d) => d.id));
    for (const [id, row] of this.rows) {
      if (!ids.has(id)) {
        row.tr.remove();
        this.rows.delete(id);
      }
    }
    drifters.forEach((d, index) => {
      let row = this.rows.get(d.id);
      if (!row) {
        row = this.row(d.id);
        this.rows.set(d.id, row);
      }
      if (this.body.children[index] !== row.tr) this.body.insertBefore(row.tr, this.body.children[index] ?? null);
      const age = d.last ? (now - d.last.tMs) / 1000 : null;
      const alerts = Object.keys(d.alerts).filter(isAlertKind).length;
      setText(row.name, d.name);
      row.flag.hidden = alerts === 0;
      row.flag.title = `${alerts} kind(s) of open alert`;
      setText(row.path, d.branchReached && d.branchReached !== d.pathChoice ? `${d.pathChoice} (in ${d.branchReached})` : d.pathChoice);
      setText(row.mode, d.last?.mode ?? "—");
      row.mode.className = d.last ? `dn-mode dn-mode--${d.last.mode}` : "dn-mode";
      setText(row.age, age === null ? "no fix" : formatAge(age));
      row.age.className = `dn-age dn-age--${freshness(age, staleAfterS)}`;
      setText(row.battery, formatBattery(d.last?.batteryV ?? null));
      row.tr.classList.toggle("dn-row--selected", d.id === selected);
      row.tr.setAttribute("aria-selected", d.id === selected ? "true" : "false");
    });
  }

  private row(id: number): Row {
    const name = h("span");
    const flag = h("span", { class: "dn-flag", "aria-label": "has open alerts" }, "!");
    const path = h("td");
    const mode = h("span");
    const age = h("td");
    const battery = h("td");
    const tr = h(
      "tr",
      { class: "dn-row", "data-drifter-id": String(id), tabindex: "0", onclick: () => this.onSelect(id), onkeydown: (e: KeyboardEvent) => (e.key === "Enter" || e.key === " ") && (e.preventDefault(), this.onSelect(id)) },
      h("td", null, name, flag),
      path,
      h("td", null, mode),
      age,
      battery,
    );
    return { tr, name, flag, path, mode, age, battery };
  }
}

export interface DetailData {
  drifter: DrifterState;
  inUse: ManifestPolicy | null;
  now: number;
}

export class DetailPanel {
  readonly el = h("section", { class: "dn-detail", "data-testid": "drifter-detail", "aria-label": "Drifter detail" });
  private shown: number | null | undefined = undefined;
  private values: Record<string, HTMLElement> = {};
  private fixesBody: HTMLElement | null = null;
  private drawnTrack: readonly Fix[] | null = null;

  constructor(private readonly onClose: () => void) {}

  update(data: DetailData | null): void {
    const id = data?.drifter.id ?? null;
    if (id !== this.shown) this.build(data);
    if (!data) return;
    const d = data.drifter;
    const reported = d.last?.policySha ?? null;
    const policy = data.inUse ? `${data.inUse.window} · ${shortSha(data.inUse.sha256)}` : reported ? `${shortSha(reported)} (not in its manifest)` : "—";
    const values: Record<string, string> = {
      path: d.branchReached ? `${d.pathChoice} (in ${d.branchReached})` : `${d.pathChoice} (no branch yet)`,
      mode: d.last?.mode ?? "—",
      last: d.last ? `${formatClock(d.last.t)}, ${formatAge((data.now - d.last.tMs) / 1000)} ago` : "none",
      battery: formatBattery(d.last?.batteryV ?? null),
      actuated: formatPercent(d.actuatedFraction),
      policy,
      fixes: String(d.fixCount),
    };
    for (const [key, text] of Object.entries(values)) if (this.values[key]) setText(this.values[key]!, text);
    if (this.fixesBody && this.drawnTrack !== d.track) {
      this.drawnTrack = d.track;
      clear(
        this.fixesBody,
        d.track.slice(-8).reverse().map((f) => h("tr", null, h("td", null, formatClock(f.t)), h("td", null, h("span", { class: `dn-mode dn-mode--${f.mode}` }, f.mode)), h("td", null, `${f.lat.toFixed(5)}, ${f.lon.toFixed(5)}`), h("td", null, formatBattery(f.batteryV)))),
      );
    }
  }

  private build(data: DetailData | null): void {
    this.shown = data?.drifter.id ?? null;
    this.values = {};
    this.fixesBody = null;
    this.drawnTrack = null;
    if (!data) {
      clear(this.el, h("h3", null, "Drifter"), h("p", { class: "dn-muted" }, "Select a drifter on the map or in the list for its battery, time actuated, policy and recent fixes."));
      return;
    }
    const row = (key: string, label: string) => {
      const dd = h("dd", { "data-testid": `detail-${key}` });
      this.values[key] = dd;
      return h("div", { class: "dn-kv" }, h("dt", null, label), dd);
    };
    this.fixesBody = h("tbody");
    clear(
      this.el,
      h("div", { class: "dn-detail-head" }, h("h3", null, data.drifter.name), h("button", { type: "button", class: "dn-link-button", onclick: () => this.onClose() }, "Close")),
      h("dl", { class: "dn-kvs" }, row("path", "Path choice"), row("mode", "Mode"), row("last", "Last fix"), row("battery", "Battery"), row("actuated", "Time actuated"), row("policy", "Policy in use"), row("fixes", "Fixes stored")),
      h(
        "table",
        { class: "dn-fixes", "data-testid": "recent-fixes" },
        h("caption", null, "Recent fixes"),
        h("thead", null, h("tr", null, h("th", { scope: "col" }, "Time"), h("th", { scope: "col" }, "Mode"), h("th", { scope: "col" }, "Lat, lon"), h("th", { scope: "col" }, "Battery"))),
        this.fixesBody,
      ),
    );
  }
}
