/** Step 3: path choices: for each, which regions are shore (avoided) and which are centre
 * (aimed for). One column per path choice; the map colours the chosen column's regions. */
import { problemOf, unwrap, type PathChoice } from "../../api/client";
import { clear, h, statusLine } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";
import { sortLabels } from "../store";
import { checkPathChoice, type PathChoiceDraft } from "../validate";

interface Draft extends PathChoiceDraft {
  original: string | null; // server name, null for a new one
  error: string | null;
}

const same = (a: Draft, b: PathChoice) => a.name === b.name && [...a.shore].sort().join() === [...b.shore].sort().join() && [...a.center].sort().join() === [...b.center].sort().join();

export function pathsSection(env: SectionEnv): Section {
  const { ctx, data, regions } = env;
  let drafts: Draft[] = [];
  let shown = 0;
  const boxes = new Map<string, HTMLInputElement>();
  let badges: HTMLElement[] = [];
  const table = h("table", { class: "dn-choices" });
  const status = statusLine();
  const newName = h("input", { type: "text", id: "dn-new-choice", maxlength: 32, placeholder: "e.g. west", autocomplete: "off" });
  const newError = h("p", { class: "dn-field-error", role: "alert" });
  newError.hidden = true;
  const saveBtn = h("button", { type: "button", class: "dn-button dn-button--primary", onclick: () => void saveAll() }, "Save path choices");

  const fromServer = (cs: PathChoice[]) => {
    drafts = cs.map((c) => ({ name: c.name, shore: [...c.shore], center: [...c.center], original: c.name, error: null }));
    shown = Math.min(shown, Math.max(0, drafts.length - 1));
    render();
  };

  const paint = () => {
    const d = drafts[shown];
    const roles = new Map<string, "shore" | "center" | null>();
    if (d) {
      d.shore.forEach((r) => roles.set(r, "shore"));
      d.center.forEach((r) => roles.set(r, "center"));
    }
    regions.setRoles(roles);
  };

  const render = () => {
    const labels = sortLabels(regions.labels().filter(Boolean));
    boxes.clear();
    const head1 = h("tr", null, h("th", { rowspan: 2, scope: "col" }, "Region"));
    const head2 = h("tr");
    drafts.forEach((d, i) => {
      const nameInput = h("input", {
        type: "text",
        value: d.name,
        maxlength: 32,
        class: "dn-choice-name",
        "aria-label": `Name of path choice ${d.original ?? "new"}`,
        onchange: () => {
          d.name = nameInput.value.trim();
          render();
        },
      });
      const radio = h("input", { type: "radio", name: "dn-show-choice", checked: i === shown, "aria-label": `Show ${d.name || "new path choice"} on the map`, onchange: () => { shown = i; paint(); } });
      head1.append(h("th", { colspan: 2, scope: "colgroup", class: "dn-choice-head" }, h("div", { class: "dn-choice-title" }, radio, nameInput)));
      head2.append(h("th", { scope: "col", class: "dn-role-shore" }, "shore"), h("th", { scope: "col", class: "dn-role-center" }, "centre"));
    });
    const rows = labels.map((label) => {
      const tr = h("tr", null, h("th", { scope: "row" }, label));
      drafts.forEach((d, i) => {
        for (const role of ["shore", "center"] as const) {
          const other = role === "shore" ? "center" : "shore";
          const box: HTMLInputElement = h("input", {
            type: "checkbox",
            checked: d[role].includes(label),
            "aria-label": `${d.name || "new"}: ${label} is ${role === "shore" ? "shore" : "centre"}`,
            onchange: () => {
              // update in place (no re-render: the box the operator just ticked stays put)
              d[role] = box.checked ? [...d[role], label] : d[role].filter((x) => x !== label);
              if (box.checked) {
                d[other] = d[other].filter((x) => x !== label);
                const partner = boxes.get(`${i}\u0000${label}\u0000${other}`);
                if (partner) partner.checked = false;
              }
              d.error = null;
              refreshMeta();
            },
          });
          boxes.set(`${i}\u0000${label}\u0000${role}`, box);
          tr.append(h("td", { class: `dn-role-${role}` }, box));
        }
      });
      return tr;
    });
    const foot = h("tr", null, h("th", { scope: "row" }));
    badges = [];
    drafts.forEach((d) => {
      const badge = h("span", { class: "dn-badge" });
      badges.push(badge);
      foot.append(
        h("td", { colspan: 2, class: "dn-choice-foot" },
          badge,
          h("button", { type: "button", class: "dn-icon-button", "aria-label": `Delete path choice ${d.name}`, title: "Delete", onclick: () => void remove(d) }, "✕"),
          d.error ? h("p", { class: "dn-field-error", role: "alert" }, d.error) : null),
      );
    });
    clear(table, h("caption", null, "Tick which regions each path choice avoids (shore, red) and aims for (centre, green)."), h("thead", null, head1, head2), h("tbody", null, ...rows), h("tfoot", null, foot));
    if (!labels.length) table.append(h("tbody", null, h("tr", null, h("td", { class: "dn-empty" }, "Draw and save regions first."))));
    refreshMeta();
  };

  /** Badges, the Save button and the map colours after a tick (no table rebuild). */
  const refreshMeta = () => {
    const server = data.get("choices") ?? [];
    drafts.forEach((d, i) => {
      const s1 = server.find((c) => c.name === d.original);
      const state = !d.original ? "new" : s1 && same(d, s1) ? "saved" : "changed";
      const b = badges[i];
      if (b) {
        b.textContent = state;
        b.className = `dn-badge dn-badge--${state}`;
      }
    });
    saveBtn.disabled = drafts.every((d) => d.original && server.some((c) => c.name === d.original && same(d, c)));
    paint();
  };

  const saveAll = async () => {
    const labels = regions.labels();
    const server = data.get("choices") ?? [];
    let ok = true;
    for (const d of drafts) {
      const others = drafts.filter((x) => x !== d).map((x) => x.name);
      const errs = checkPathChoice(d, labels, others);
      d.error = Object.values(errs)[0] ?? null;
      if (d.error) ok = false;
    }
    if (!ok) {
      render();
      status.set("Fix the path choices marked in red.", "error");
      return;
    }
    status.set("Saving…", "busy");
    let saved = 0;
    for (const d of drafts) {
      const s = server.find((c) => c.name === d.original);
      if (s && same(d, s)) continue;
      const body = { name: d.name, shore: sortLabels(d.shore), center: sortLabels(d.center) };
      try {
        if (d.original) {
          await unwrap(ctx.api.PUT("/api/v1/missions/{mission_id}/path-choices/{name}", { params: { path: { mission_id: ctx.missionId, name: d.original } }, body }));
        } else {
          await unwrap(ctx.api.POST("/api/v1/missions/{mission_id}/path-choices", { params: { path: { mission_id: ctx.missionId } }, body }));
        }
        d.original = d.name;
        d.error = null;
        saved += 1;
      } catch (err) {
        d.error = problemOf(err).message;
        ok = false;
      }
    }
    const keep = drafts.filter((d) => !d.original);
    const cs = await data.load("choices");
    drafts = [
      ...cs.map((c) => {
        const local = drafts.find((d) => d.original === c.name);
        return local && local.error ? local : { name: c.name, shore: [...c.shore], center: [...c.center], original: c.name, error: null };
      }),
      ...keep,
    ];
    render();
    status.set(ok ? `Saved ${saved} path choice${saved === 1 ? "" : "s"}.` : "Some path choices were not saved; see the messages in the table.", ok ? "ok" : "error");
  };

  const remove = async (d: Draft) => {
    if (!d.original) {
      drafts = drafts.filter((x) => x !== d);
      render();
      return;
    }
    if (!window.confirm(`Delete path choice ${d.original}?`)) return;
    try {
      await unwrap(ctx.api.DELETE("/api/v1/missions/{mission_id}/path-choices/{name}", { params: { path: { mission_id: ctx.missionId, name: d.original } } }));
      drafts = drafts.filter((x) => x !== d);
      await data.load("choices");
      status.set(`Deleted ${d.original}.`, "ok");
    } catch (err) {
      d.error = problemOf(err).message;
      render();
    }
  };

  const add = h("form", {
    class: "dn-inline-form",
    onsubmit: (e: Event) => {
      e.preventDefault();
      const name = newName.value.trim();
      const msg = !name ? "Give the path choice a name." : name.length > 32 ? "At most 32 characters." : drafts.some((d) => d.name === name) ? `${name} exists already.` : null;
      newError.textContent = msg ?? "";
      newError.hidden = !msg;
      if (msg) return;
      drafts.push({ name, shore: [], center: [], original: null, error: null });
      shown = drafts.length - 1;
      newName.value = "";
      render();
    },
  }, h("label", { for: "dn-new-choice" }, "New path choice"), newName, h("button", { type: "submit", class: "dn-button" }, "Add path choice"), newError);

  const el = h(
    "section",
    null,
    h("h2", null, "Path choices"),
    h("p", { class: "dn-lead" }, "A path choice is a route through the reach: the drifter keeps off its shore regions and heads for its centre regions. The radio button picks which one the map colours."),
    h("div", { class: "dn-scroll-x" }, table),
    h("div", { class: "dn-actions" }, saveBtn, status.el),
    add,
  );
  const offChoices = data.watch("choices", fromServer);
  const offRegions = regions.onChange(render);
  return {
    title: "Paths",
    el,
    show() {
      render();
    },
    hide() {
      regions.setRoles(new Map());
    },
    destroy() {
      offChoices();
      offRegions();
    },
  };
}
