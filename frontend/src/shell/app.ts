/** The app shell: header (mission picker, Planner / Dashboard), sign-in box, view mounting. */
import { createApi, problemOf, unwrap, type Api, type Mission } from "../api/client";
import type { AppConfig } from "../api/config";
import type { ApiProblem } from "../api/errors";
import { normalizeToken, type TokenStore } from "../api/token";
import type { Unmount, ViewContext } from "../context";
import { mountDashboard } from "../dashboard/index";
import { createMissionMap } from "../map";
import { mountPlanner, mountNewMission, type PlannerHandle } from "../planner/index";
import { clear, h } from "../ui/dom";
import { formatRoute, parseRoute, sameView, type Route } from "./router";

export class App {
  readonly api: Api;
  private readonly header: HTMLElement;
  private readonly main: HTMLElement;
  private readonly toast: HTMLElement;
  private readonly picker: HTMLSelectElement;
  private readonly nav: HTMLElement;
  private missions: Mission[] = [];
  private route: Route = { view: "home" };
  private mounted: { route: Route; unmount: Unmount; planner?: PlannerHandle; abort: AbortController } | null = null;
  private signInShown = false;

  constructor(
    root: HTMLElement,
    readonly tokens: TokenStore,
    readonly config: AppConfig,
  ) {
    this.api = createApi({ tokens, onAuthProblem: (p) => this.authProblem(p) });
    this.picker = h("select", { "aria-label": "Mission", class: "dn-picker", onchange: () => this.pick() });
    this.nav = h("nav", { class: "dn-nav", "aria-label": "Views" });
    this.header = h(
      "header",
      { class: "dn-header" },
      h("a", { class: "dn-brand", href: "#/", title: "driftnav" }, h("span", { class: "dn-logo", "aria-hidden": "true" }), "driftnav"),
      h("div", { class: "dn-picker-wrap" }, this.picker),
      this.nav,
      h("div", { class: "dn-spacer" }),
      h("button", { type: "button", class: "dn-link-button", onclick: () => this.signOut() }, "Sign out"),
    );
    this.main = h("main", { class: "dn-main", id: "main" });
    this.toast = h("div", { class: "dn-toast", role: "status", "aria-live": "polite" });
    clear(root, this.header, this.main, this.toast);
    window.addEventListener("hashchange", () => void this.navigate());
  }

  async start(): Promise<void> {
    if (!this.tokens.get()) {
      this.showSignIn(null);
      return;
    }
    await this.refreshMissions();
    await this.navigate();
  }

  notify(message: string, kind: "info" | "error" = "info"): void {
    this.toast.textContent = message;
    this.toast.dataset.kind = kind;
    this.toast.classList.add("dn-toast--on");
    window.clearTimeout((this.toast as unknown as { timer?: number }).timer);
    (this.toast as unknown as { timer?: number }).timer = window.setTimeout(() => this.toast.classList.remove("dn-toast--on"), kind === "error" ? 8000 : 3500);
  }

  async refreshMissions(selectId?: number): Promise<Mission[]> {
    try {
      this.missions = await unwrap(this.api.GET("/api/v1/missions"));
    } catch (err) {
      const p = problemOf(err);
      if (p.status !== 401) this.notify(p.message, "error");
      this.missions = [];
    }
    this.renderPicker(selectId);
    return this.missions;
  }

  private renderPicker(selectId?: number): void {
    const current = selectId ?? ("missionId" in this.route ? this.route.missionId : undefined);
    clear(
      this.picker,
      ...this.missions.map((m) => h("option", { value: String(m.id), selected: m.id === current }, m.title ? `${m.name} — ${m.title}` : m.name)),
      h("option", { value: "new", selected: this.route.view === "new" }, "+ New mission…"),
    );
  }

  private pick(): void {
    const v = this.picker.value;
    if (v === "new") location.hash = formatRoute({ view: "new" });
    else location.hash = formatRoute(this.route.view === "fleet" ? { view: "fleet", missionId: Number(v) } : { view: "plan", missionId: Number(v), section: "mission" });
  }

  private renderNav(): void {
    const id = "missionId" in this.route ? this.route.missionId : null;
    const link = (label: string, route: Route | null, active: boolean) =>
      route
        ? h("a", { href: formatRoute(route), class: "dn-nav-link", "aria-current": active ? "page" : undefined }, label)
        : h("span", { class: "dn-nav-link dn-nav-link--off", "aria-disabled": "true" }, label);
    clear(
      this.nav,
      link("Planner", id ? { view: "plan", missionId: id, section: "mission" } : null, this.route.view === "plan" || this.route.view === "new"),
      link("Dashboard", id ? { view: "fleet", missionId: id } : null, this.route.view === "fleet"),
    );
  }

  async navigate(): Promise<void> {
    if (this.signInShown) return;
    const route = parseRoute(location.hash);
    if (route.view === "home") {
      const first = this.missions[0];
      location.replace(formatRoute(first ? { view: "plan", missionId: first.id, section: "mission" } : { view: "new" }));
      return;
    }
    const previous = this.mounted;
    this.route = route;
    this.renderNav();
    this.renderPicker();
    if (previous && sameView(previous.route, route) && route.view === "plan" && previous.planner) {
      previous.route = route;
      previous.planner.setSection(route.section);
      return;
    }
    previous?.abort.abort();
    previous?.unmount();
    this.mounted = null;
    clear(this.main);
    const abort = new AbortController();
    if (route.view === "new") {
      const unmount = mountNewMission(this.main, {
        api: this.api,
        config: this.config,
        createMap: (el, o) => createMissionMap(el, { tileUrl: this.config.tile_url, tileAttribution: this.config.tile_attribution, ...o }),
        notify: (m, k) => this.notify(m, k),
        created: async (m) => {
          await this.refreshMissions(m.id);
          location.hash = formatRoute({ view: "plan", missionId: m.id, section: "regions" });
        },
      });
      this.mounted = { route, unmount, abort };
      return;
    }
    let mission: Mission;
    try {
      mission = await unwrap(this.api.GET("/api/v1/missions/{mission_id}", { params: { path: { mission_id: route.missionId } } }));
    } catch (err) {
      const p = problemOf(err);
      clear(this.main, h("section", { class: "dn-placeholder" }, h("h2", null, "Mission not available"), h("p", { role: "alert" }, p.message), h("p", null, h("a", { href: "#/" }, "Back to the first mission"))));
      this.mounted = { route, unmount: () => undefined, abort };
      return;
    }
    const ctx: ViewContext = {
      api: this.api,
      tokens: this.tokens,
      config: this.config,
      missionId: mission.id,
      mission,
      createMap: (el, o) => createMissionMap(el, { tileUrl: this.config.tile_url, tileAttribution: this.config.tile_attribution, ...o }),
      signal: abort.signal,
      notify: (m, k) => this.notify(m, k),
    };
    if (route.view === "plan") {
      const planner = mountPlanner(this.main, ctx, route.section, {
        missionChanged: (m) => void this.refreshMissions(m.id),
        missionDeleted: async () => {
          await this.refreshMissions();
          location.hash = "#/";
        },
      });
      this.mounted = { route, unmount: planner.unmount, planner, abort };
    } else {
      const unmount = mountDashboard(this.main, ctx);
      this.mounted = { route, unmount, abort };
    }
  }

  private authProblem(p: ApiProblem): void {
    if (p.status === 401) this.showSignIn(p.message);
    else this.notify(p.message, "error");
  }

  private signOut(): void {
    this.tokens.clear();
    this.mounted?.abort.abort();
    this.mounted?.unmount();
    this.mounted = null;
    this.showSignIn(null);
  }

  /** The sign-in box: paste an operator token (from `make run` or `driftnav token create`). */
  showSignIn(problem: string | null): void {
    if (this.signInShown) {
      const msg = this.main.querySelector(".dn-signin .dn-field-error");
      if (msg && problem) {
        msg.textContent = problem;
        (msg as HTMLElement).hidden = false;
      }
      return;
    }
    this.signInShown = true;
    this.mounted?.abort.abort();
    this.mounted?.unmount();
    this.mounted = null;
    this.header.classList.add("dn-header--signedout");
    const input = h("input", { type: "password", id: "dn-token", name: "token", autocomplete: "off", spellcheck: "false", placeholder: "dn_…", required: true });
    const error = h("p", { class: "dn-field-error", id: "dn-token-error", role: "alert" }, problem ?? "");
    error.hidden = !problem;
    input.setAttribute("aria-describedby", "dn-token-hint dn-token-error");
    const form = h(
      "form",
      {
        class: "dn-signin",
        "aria-labelledby": "dn-signin-title",
        onsubmit: async (e: Event) => {
          e.preventDefault();
          const token = normalizeToken(input.value);
          if (!token) {
            error.textContent = "Paste the whole token: it starts with dn_ and has no spaces.";
            error.hidden = false;
            return;
          }
          this.tokens.set(token);
          try {
            this.missions = await unwrap(this.api.GET("/api/v1/missions"));
          } catch (err) {
            const p = problemOf(err);
            this.tokens.clear();
            error.textContent = p.status === 401 ? "That token is unknown or revoked." : p.message;
            error.hidden = false;
            return;
          }
          this.signInShown = false;
          this.header.classList.remove("dn-header--signedout");
          this.renderPicker();
          await this.navigate();
        },
      },
      h("h1", { id: "dn-signin-title" }, "Sign in to driftnav"),
      h("label", { for: "dn-token" }, "Operator token"),
      input,
      h("p", { class: "dn-hint", id: "dn-token-hint" }, "make run prints a link with the token; or run driftnav token create --role planner --name you and paste what it prints."),
      error,
      h("button", { type: "submit", class: "dn-button dn-button--primary" }, "Sign in"),
    );
    clear(this.main, h("div", { class: "dn-signin-wrap" }, form));
    input.focus();
  }
}
