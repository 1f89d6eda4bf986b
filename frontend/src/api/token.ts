/** Operator bearer tokens: taken once from the address bar, kept in localStorage.
 *
 * `make run` prints a URL such as `http://127.0.0.1:8000/#token=dn_…`; on first load the token
 * is moved from the URL (`#token=` or `?token=`) into storage and the URL is rewritten without
 * it, so it does not stay in the history, in bookmarks or in screenshots. */

export const TOKEN_KEY = "driftnav.token";

export interface KeyValueStore {
  getItem(key: string): string | null;
  setItem(key: string, value: string): void;
  removeItem(key: string): void;
}

export interface UrlToken {
  /** The token found in the URL, or null. */
  token: string | null;
  /** The URL with the token removed (equal to the input when there was none). */
  url: string;
}

/** Find `token=` in the query string or at the start of the fragment and strip it. A fragment
 * `#token=T&/missions/1/plan` keeps `#/missions/1/plan`. */
export function takeTokenFromUrl(href: string): UrlToken {
  const url = new URL(href);
  let token: string | null = null;
  const fromQuery = url.searchParams.get("token");
  if (fromQuery !== null) {
    url.searchParams.delete("token");
    token = fromQuery.trim() || null;
  }
  const hash = url.hash.replace(/^#/, "");
  if (hash.startsWith("token=")) {
    const amp = hash.indexOf("&");
    const raw = amp < 0 ? hash.slice(6) : hash.slice(6, amp);
    const rest = amp < 0 ? "" : hash.slice(amp + 1);
    token = decodeURIComponent(raw).trim() || token;
    url.hash = rest;
  }
  if (token === null) return { token: null, url: href };
  let out = url.toString();
  if (out.endsWith("#")) out = out.slice(0, -1);
  if (out.endsWith("?")) out = out.slice(0, -1);
  return { token, url: out };
}

/** A token as the operator pasted it: trimmed, an optional "Bearer " prefix dropped. Returns
 * null for something that cannot be a token (empty, whitespace or control characters inside). */
export function normalizeToken(text: string): string | null {
  const t = text.trim().replace(/^bearer\s+/i, "");
  if (!t || /[\s\x00-\x1f\x7f]/.test(t)) return null;
  return t;
}

export class TokenStore {
  constructor(private readonly storage: KeyValueStore) {}

  get(): string | null {
    try {
      return this.storage.getItem(TOKEN_KEY);
    } catch {
      return null; // storage disabled (private mode): behave as signed out
    }
  }

  set(token: string): void {
    try {
      this.storage.setItem(TOKEN_KEY, token);
    } catch {
      /* kept for this page only */
    }
  }

  clear(): void {
    try {
      this.storage.removeItem(TOKEN_KEY);
    } catch {
      /* nothing kept */
    }
  }

  /** Move a token from `href` into storage; returns the URL to show instead (or null if
   * unchanged). */
  adoptFromUrl(href: string): string | null {
    const { token, url } = takeTokenFromUrl(href);
    if (token === null) return null;
    const clean = normalizeToken(token);
    if (clean) this.set(clean);
    return url;
  }
}

export class MemoryStore implements KeyValueStore {
  private readonly items = new Map<string, string>();
  getItem(key: string): string | null {
    return this.items.get(key) ?? null;
  }
  setItem(key: string, value: string): void {
    this.items.set(key, value);
  }
  removeItem(key: string): void {
    this.items.delete(key);
  }
}
