/** A few DOM helpers: the app builds its UI from plain elements (no framework). */

type Child = Node | string | number | null | undefined | false;
type Attrs = Record<string, unknown>;

/** `h("button", {class: "x", onclick: fn, "aria-label": "…"}, "text", child…)` */
export function h<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Attrs | null = null, ...children: (Child | Child[])[]): HTMLElementTagNameMap[K] {
  const el = document.createElement(tag);
  if (attrs) {
    for (const [key, value] of Object.entries(attrs)) {
      if (value === undefined || value === null || value === false) continue;
      if (key.startsWith("on") && typeof value === "function") {
        el.addEventListener(key.slice(2), value as EventListener);
      } else if (key === "class") {
        el.className = String(value);
      } else if (key === "text") {
        el.textContent = String(value);
      } else if (key === "style" && typeof value === "object") {
        Object.assign(el.style, value);
      } else if (key in el && typeof value !== "string") {
        (el as unknown as Record<string, unknown>)[key] = value;
      } else {
        el.setAttribute(key, value === true ? "" : String(value));
      }
    }
  }
  append(el, children);
  return el;
}

export function append(el: Element, children: (Child | Child[])[]): void {
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : String(c));
  }
}

export function clear(el: Element, ...children: (Child | Child[])[]): void {
  el.replaceChildren();
  append(el, children);
}

let uid = 0;
export function uniqueId(prefix = "dn"): string {
  uid += 1;
  return `${prefix}-${uid}`;
}

export interface Field {
  wrap: HTMLElement;
  input: HTMLInputElement | HTMLSelectElement | HTMLTextAreaElement;
  error: HTMLElement;
  setError(message: string | null): void;
}

/** A labelled form field with its unit and an error line announced to screen readers. */
export function field(
  label: string,
  input: HTMLInputElement | HTMLSelectElement | HTMLTextAreaElement,
  opts: { unit?: string; hint?: string; name?: string } = {},
): Field {
  const id = input.id || uniqueId("f");
  input.id = id;
  if (opts.name) input.name = opts.name;
  const error = h("p", { class: "dn-field-error", id: `${id}-error`, role: "alert" });
  error.hidden = true;
  const hint = opts.hint ? h("p", { class: "dn-hint", id: `${id}-hint` }, opts.hint) : null;
  input.setAttribute("aria-describedby", [hint ? `${id}-hint` : "", `${id}-error`].filter(Boolean).join(" "));
  const wrap = h(
    "div",
    { class: "dn-field" },
    h("label", { for: id }, label),
    h("div", { class: "dn-input-row" }, input, opts.unit ? h("span", { class: "dn-unit", "aria-hidden": "true" }, opts.unit) : null),
    hint,
    error,
  );
  return {
    wrap,
    input,
    error,
    setError(message) {
      error.textContent = message ?? "";
      error.hidden = !message;
      input.setAttribute("aria-invalid", message ? "true" : "false");
      wrap.classList.toggle("dn-field--invalid", Boolean(message));
    },
  };
}

export function numberInput(value: number | string | null | undefined, attrs: Attrs = {}): HTMLInputElement {
  return h("input", { type: "number", step: "any", inputmode: "decimal", value: value ?? "", ...attrs });
}

export function textInput(value: string | null | undefined, attrs: Attrs = {}): HTMLInputElement {
  return h("input", { type: "text", value: value ?? "", autocomplete: "off", spellcheck: "false", ...attrs });
}

/** A status line for an action (button) that shows progress, success or the API's message. */
export function statusLine(): { el: HTMLElement; set(message: string, kind?: "info" | "ok" | "error" | "busy"): void } {
  const el = h("p", { class: "dn-status", role: "status", "aria-live": "polite" });
  return {
    el,
    set(message, kind = "info") {
      el.textContent = message;
      el.dataset.kind = kind;
      el.setAttribute("role", kind === "error" ? "alert" : "status");
    },
  };
}

/** Save a text/blob as a download. */
export function download(name: string, data: BlobPart, type: string): void {
  const url = URL.createObjectURL(new Blob([data], { type }));
  const a = h("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

/** Text for Leaflet tooltips and popups, which set innerHTML: a node holding `text` as text
 * (labels and names come from operators and must never be read as markup). */
export function textNode(text: string, tag: keyof HTMLElementTagNameMap = "span"): HTMLElement {
  const el = document.createElement(tag);
  el.textContent = text;
  return el;
}
