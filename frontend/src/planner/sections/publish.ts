/** Step 8: publish the policy set (what drifters download through their manifests) and
 * assign drifters to path choices. */
import { problemOf, unwrap, type Drifter, type Schemas } from "../../api/client";
import { clear, h, statusLine } from "../../ui/dom";
import { flagLine, policySet } from "../policySet";
import type { Section, SectionEnv } from "../section";

export function publishSection(env: SectionEnv): Section {
  const { ctx, data } = env;
  const setTable = h("table", { class: "dn-table", "aria-label": "Policy set" });
  const pubStatus = statusLine();
  const readiness = h("p", { class: "dn-hint", "data-testid": "set-readiness" });
  const problemList = h("ul", { "aria-label": "Publication problems" });
  const overrideBox = h("input", { type: "checkbox", id: "dn-override", onchange: () => syncButton() });
  const reason = h("input", { type: "text", id: "dn-override-reason", maxlength: 500, autocomplete: "off", placeholder: "e.g. trial run; the re-solve finishes after launch", oninput: () => syncButton() });
  const overrideSet = h("fieldset", null,
    h("legend", null, "Override"),
    h("label", { class: "dn-check" }, overrideBox, "Publish despite these problems"),
    h("div", { class: "dn-field" }, h("label", { for: "dn-override-reason" }, "Reason for the override"), reason,
      h("p", { class: "dn-hint" }, "Recorded on the publication with your token's name and the problems overridden; drifter manifests mark its policies.")));
  const publishBtn = h("button", { type: "button", class: "dn-button dn-button--primary", onclick: () => void publish() }, "Publish policy set");
  const drifterTable = h("table", { class: "dn-table", "aria-label": "Drifters" });
  const drStatus = statusLine();
  const newName = h("input", { type: "text", id: "dn-new-drifter", maxlength: 64, autocomplete: "off", placeholder: "e.g. fsn-07" });
  const newChoice = h("select", { id: "dn-new-drifter-choice" });
  const secret = h("div", { class: "dn-secret", role: "status" });
  let pubs: Schemas["PublicationOut"][] = [];
  const pubInfo = h("p", { class: "dn-hint", "data-testid": "publication" });
  const pubList = h("ul", { class: "dn-jobs", "aria-label": "Publications" });

  const loadPublications = async () => {
    try {
      const list = await unwrap(ctx.api.GET("/api/v1/missions/{mission_id}/publications", { params: { path: { mission_id: ctx.missionId } } }));
      pubs = [...list].sort((a, b) => b.id - a.id);
    } catch (err) {
      pubInfo.textContent = problemOf(err).message;
    }
    renderSet();
  };

  const when = (iso: string) => `${new Date(iso).toLocaleString("en-GB", { timeZone: "UTC" })} UTC`;

  const renderPublications = () => {
    const latest = pubs[0] ?? null;
    pubInfo.textContent = latest ? `Publication #${latest.id} by ${latest.created_by}, ${when(latest.created_at)}: drifters are served these ${latest.entries.length} policies.` : "Nothing published yet: drifters are served the newest policy of each window.";
    clear(pubList, ...pubs.map((p) => h("li", { class: "dn-job", "data-publication": String(p.id) },
      h("div", { class: "dn-job-head" },
        h("span", { class: "dn-job-title" }, `#${p.id}`),
        p.override ? h("span", { class: "dn-badge dn-badge--changed" }, "override") : null,
        h("span", { class: "dn-job-meta" }, `${p.created_by}, ${when(p.created_at)} · ${p.entries.length} policies`)),
      p.override ? [
        h("p", { class: "dn-job-meta", "data-testid": "override-reason" }, `Published despite ${p.override.problems.length} problem${p.override.problems.length === 1 ? "" : "s"} by ${p.override.by}: “${p.override.reason}”`),
        h("ul", { "aria-label": `Problems overridden by publication #${p.id}` }, ...p.override.problems.map((x) => h("li", null, x.message))),
      ] : null)));
  };

  const syncButton = () => {
    const check = data.get("readiness");
    const needsOverride = Boolean(check && !check.ready && !check.blocked);
    overrideSet.hidden = !needsOverride;
    publishBtn.disabled = !check || check.blocked || (needsOverride && !(overrideBox.checked && reason.value.trim()));
  };

  const renderSet = () => {
    const ws = (data.get("windows") ?? []).map((w) => w.name);
    const cs = (data.get("choices") ?? []).map((c) => c.name);
    const check = data.get("readiness");
    const set = policySet(ws, cs, data.get("policies") ?? [], data.get("jobs") ?? [], check);
    const latest = pubs[0] ?? null;
    clear(setTable,
      h("thead", null, h("tr", null, h("th", { scope: "col" }, "Window"), h("th", { scope: "col" }, "Path"), h("th", { scope: "col" }, "Policy"), h("th", { scope: "col" }, "State"), h("th", { scope: "col" }, "Published"))),
      h("tbody", null, ...set.map((e) => {
        const pub = latest?.entries.find((x) => x.window === e.window && x.path_choice === e.path_choice) ?? null;
        return h("tr", { "data-pair": `${e.window}/${e.path_choice}` },
          h("th", { scope: "row" }, e.window), h("td", null, e.path_choice),
          h("td", { class: "num" }, e.policy ? `#${e.policy.id} · ${e.policy.sha256.slice(0, 8)}` : "—"),
          h("td", null,
            (e.flags as string[]).includes(e.state) ? null : h("span", { class: `dn-badge dn-badge--${e.state === "ready" ? "saved" : e.state === "failed" ? "failed" : e.state === "solving" ? "running" : "changed"}` }, e.state),
            e.flags.map(flagLine)),
          h("td", { class: "num" }, pub ? (pub.policy_id === e.policy?.id ? `#${pub.policy_id} ✓` : `#${pub.policy_id} (older)`) : "—"));
      })));
    renderPublications();
    clear(problemList, ...(check && !check.ready ? check.problems.map((p) => h("li", { "data-kind": p.kind }, p.message)) : []));
    problemList.hidden = !problemList.children.length;
    readiness.textContent = !set.length ? "Add tidal windows and path choices first." : !check ? "Checking the policy set…" : check.ready ? `All ${set.length} policies are ready: current, certified and feasible, and the windows cover the cycle.` : check.blocked ? `Not ready: ${check.refusal}.` : "Publishing is refused for these problems; solve again, or give an override with a reason:";
    syncButton();
  };

  const publish = async () => {
    const check = data.get("readiness");
    const override = check && !check.ready && overrideBox.checked ? { reason: reason.value.trim() } : undefined;
    publishBtn.disabled = true;
    pubStatus.set("Publishing…", "busy");
    try {
      const pub = await unwrap(ctx.api.POST("/api/v1/missions/{mission_id}/publish", { params: { path: { mission_id: ctx.missionId } }, body: override ? { override } : undefined }), ["override.reason"]);
      pubs = [pub, ...pubs.filter((p) => p.id !== pub.id)];
      overrideBox.checked = false;
      reason.value = "";
      pubStatus.set(`Published #${pub.id}: ${pub.entries.length} policies${pub.override ? " under an override" : ""}; drifters pick them up at their next manifest sync.`, "ok");
    } catch (err) {
      pubStatus.set(problemOf(err).message, "error");
    } finally {
      renderSet();
    }
  };

  const assign = async (d: Drifter, choice: string, select: HTMLSelectElement) => {
    select.disabled = true;
    try {
      await unwrap(ctx.api.PATCH("/api/v1/drifters/{drifter_id}", { params: { path: { drifter_id: d.id } }, body: { mission_id: ctx.missionId, path_choice: choice } }));
      drStatus.set(`${d.name} now follows ${choice}.`, "ok");
      await data.load("drifters");
    } catch (err) {
      drStatus.set(`${d.name}: ${problemOf(err).message}`, "error");
      select.value = d.path_choice;
    } finally {
      select.disabled = false;
    }
  };

  const renderDrifters = () => {
    const cs = (data.get("choices") ?? []).map((c) => c.name);
    const all = data.get("drifters") ?? [];
    const mine = all.filter((d) => d.mission_id === ctx.missionId);
    const cur = newChoice.value;
    clear(newChoice, ...cs.map((c) => h("option", { value: c, selected: c === cur }, c)));
    clear(drifterTable,
      h("thead", null, h("tr", null, h("th", { scope: "col" }, "Drifter"), h("th", { scope: "col" }, "Path choice"), h("th", { scope: "col" }, ""))),
      h("tbody", null, ...mine.map((d) => {
        const sel = h("select", { "aria-label": `Path choice of ${d.name}`, onchange: () => void assign(d, sel.value, sel) }, ...cs.map((c) => h("option", { value: c, selected: c === d.path_choice }, c)));
        return h("tr", null, h("th", { scope: "row" }, d.name), h("td", null, sel),
          h("td", null, h("button", { type: "button", class: "dn-button", onclick: () => void manifest(d) }, `Manifest of ${d.name}`)));
      })));
    if (!mine.length) drifterTable.append(h("tbody", null, h("tr", null, h("td", { colspan: 3, class: "dn-empty" }, "No drifters registered on this mission yet."))));
    const others = all.length - mine.length;
    if (others) drifterTable.append(h("caption", { class: "dn-hint" }, `${others} drifter(s) on other missions.`));
  };

  const manifest = async (d: Drifter) => {
    try {
      const m = await unwrap(ctx.api.GET("/api/v1/drifters/{drifter_id}/manifest", { params: { path: { drifter_id: d.id } } }));
      drStatus.set(`${d.name} (${m.path_choice}): ${m.policies.map((p) => `${p.window} → #${p.policy_id}`).join(", ") || "no policies"}${m.missing.length ? `; missing: ${m.missing.join(", ")}` : ""}.`, m.missing.length ? "error" : "ok");
    } catch (err) {
      drStatus.set(problemOf(err).message, "error");
    }
  };

  const register = h("form", {
    class: "dn-inline-form",
    onsubmit: async (e: Event) => {
      e.preventDefault();
      const name = newName.value.trim();
      if (!name) {
        drStatus.set("Give the drifter a name.", "error");
        return;
      }
      try {
        const d = await unwrap(ctx.api.POST("/api/v1/drifters", { body: { name, mission_id: ctx.missionId, path_choice: newChoice.value } }));
        newName.value = "";
        clear(secret, h("strong", null, `${d.name}'s device secret (shown once): `), h("code", null, d.token));
        await data.load("drifters");
      } catch (err) {
        drStatus.set(problemOf(err).message, "error");
      }
    },
  }, h("label", { for: "dn-new-drifter" }, "New drifter"), newName, h("label", { for: "dn-new-drifter-choice", class: "dn-visually-hidden" }, "Path choice of the new drifter"), newChoice, h("button", { type: "submit", class: "dn-button" }, "Register"));

  const el = h("section", null,
    h("h2", null, "Publish"),
    h("p", { class: "dn-lead" }, "The policy set is one policy per window and path choice. Publishing freezes it: drifters download theirs through their manifests (and switch windows through the day), and solving again changes nothing for them until the next publish."),
    h("div", { class: "dn-scroll-x" }, setTable),
    readiness,
    problemList,
    overrideSet,
    h("div", { class: "dn-actions" }, publishBtn, pubStatus.el),
    pubInfo,
    h("h3", null, "Publications"),
    pubList,
    h("h3", null, "Drifters"),
    h("div", { class: "dn-scroll-x" }, drifterTable),
    drStatus.el, register, secret);
  const offs = [data.watch("windows", renderSet), data.watch("choices", () => { renderSet(); renderDrifters(); }), data.watch("policies", renderSet), data.watch("jobs", renderSet), data.watch("readiness", renderSet), data.watch("drifters", renderDrifters)];
  return {
    title: "Publish",
    el,
    show() {
      data.load("drifters").catch((err) => drStatus.set(problemOf(err).message, "error"));
      void loadPublications();
    },
    hide() {},
    destroy() {
      offs.forEach((f) => f());
    },
  };
}
