/** The panel's open alerts with their Acknowledge buttons, and the count beside the heading.
 * Items are kept by event id and only added, moved or removed, so a click on Acknowledge is
 * never lost to a redraw. */
import { h } from "../ui/dom";
import { ALERT_LABELS, describeAlert, isAlertKind } from "./alerts";
import { formatClock } from "./format";
import type { FleetEvent } from "./model";

/** Alerts listed at most; the rest are counted below them. */
export const ALERTS_SHOWN = 100;

export interface AlertActions {
  acknowledge(event: FleetEvent): void;
  select(drifterId: number): void;
}

interface Item {
  li: HTMLLIElement;
  ack: HTMLButtonElement;
}

export class AlertList {
  readonly el: HTMLUListElement = h("ul", { class: "dn-alerts", "data-testid": "alerts", "aria-live": "polite" });
  readonly count: HTMLElement = h("span", { class: "dn-count", "data-testid": "alert-count" }, "0");
  private readonly items = new Map<number, Item>();
  private readonly none = h("li", { class: "dn-alert dn-alert--none" }, "No open alerts.");
  private readonly more = h("li", { class: "dn-muted" });

  constructor(private readonly actions: AlertActions) {}

  /** Show `open` (in that order); `name` gives a drifter's name when its item is made. */
  update(open: readonly FleetEvent[], acknowledging: ReadonlySet<number>, name: (drifterId: number) => string | undefined): void {
    this.count.textContent = String(open.length);
    this.count.dataset.count = String(open.length);
    const shown = open.slice(0, ALERTS_SHOWN);
    const keep = new Set(shown.map((e) => e.id));
    for (const [id, item] of this.items) {
      if (!keep.has(id)) {
        item.li.remove();
        this.items.delete(id);
      }
    }
    this.none.remove();
    this.more.remove();
    shown.forEach((e, index) => {
      let item = this.items.get(e.id);
      if (!item) this.items.set(e.id, (item = this.item(e, name(e.drifterId))));
      const busy = acknowledging.has(e.id);
      item.ack.disabled = busy;
      item.ack.textContent = busy ? "Acknowledging…" : "Acknowledge";
      if (this.el.children[index] !== item.li) this.el.insertBefore(item.li, this.el.children[index] ?? null);
    });
    if (!shown.length) this.el.append(this.none);
    if (open.length > shown.length) {
      this.more.textContent = `and ${open.length - shown.length} more`;
      this.el.append(this.more);
    }
  }

  private item(e: FleetEvent, name: string | undefined): Item {
    const kind = isAlertKind(e.kind) ? e.kind : "stale";
    const ack = h("button", { type: "button", class: "dn-button dn-ack", onclick: () => this.actions.acknowledge(e) }, "Acknowledge");
    const li = h(
      "li",
      { class: `dn-alert dn-alert--${e.kind}`, "data-event-id": String(e.id), "data-kind": e.kind, "data-testid": "alert" },
      h("div", { class: "dn-alert-head" }, h("strong", null, ALERT_LABELS[kind]), " ", h("button", { type: "button", class: "dn-link-button", onclick: () => this.actions.select(e.drifterId) }, name ?? `#${e.drifterId}`), h("span", { class: "dn-muted" }, ` ${formatClock(e.t)}`)),
      h("p", null, describeAlert(e)),
      ack,
    );
    return { li, ack };
  }
}

/** "Policy mismatch", the label of an alert's kind. */
export function alertLabel(kind: string): string {
  return ALERT_LABELS[isAlertKind(kind) ? kind : "stale"];
}
