/** The one typed API client (openapi-fetch over the generated `schema.d.ts`), with the
 * operator's bearer token attached to every request. */
import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./schema";
import { ApiError, describeProblem, UNREACHABLE, type ApiProblem } from "./errors";
import type { TokenStore } from "./token";

export type Schemas = components["schemas"];
export type Api = ReturnType<typeof createClient<paths>>;
export type Mission = Schemas["MissionOut"];
export type PathChoice = Schemas["PathChoiceOut"];
export type Window = Schemas["WindowOut"];
export type Job = Schemas["JobOut"];
export type Policy = Schemas["PolicyOut"];
export type Drifter = Schemas["DrifterOut"];
export type FlowFile = Schemas["FlowFileOut"];

export { ApiError, problemOf, type ApiProblem } from "./errors";

export interface ClientOptions {
  tokens: TokenStore;
  /** Called on 401 (unknown/missing token) and 403 (role too low). */
  onAuthProblem?: (problem: ApiProblem) => void;
  baseUrl?: string;
  fetch?: typeof globalThis.fetch;
}

export function createApi(options: ClientOptions): Api {
  const api = createClient<paths>({
    baseUrl: options.baseUrl ?? "",
    fetch: options.fetch ?? ((input: Request) => globalThis.fetch(input)),
  });
  const auth: Middleware = {
    onRequest({ request }) {
      const token = options.tokens.get();
      if (token) request.headers.set("Authorization", `Bearer ${token}`);
      return request;
    },
    async onResponse({ response }) {
      if ((response.status === 401 || response.status === 403) && options.onAuthProblem) {
        let body: unknown = null;
        try {
          body = await response.clone().json();
        } catch {
          /* not JSON */
        }
        options.onAuthProblem(describeProblem(response.status, body));
      }
      return response;
    },
  };
  api.use(auth);
  return api;
}

interface Outcome<T> {
  data?: T;
  error?: unknown;
  response: Response;
}

/** The data of an openapi-fetch call, or an ApiError carrying the server's sentence and
 * per-field messages (`knownFields` lets a core sentence naming a field land next to it). */
export async function unwrap<T>(call: Promise<Outcome<T>>, knownFields: readonly string[] = []): Promise<T> {
  let outcome: Outcome<T>;
  try {
    outcome = await call;
  } catch (err) {
    if (err instanceof ApiError) throw err;
    throw new ApiError(UNREACHABLE);
  }
  if (!outcome.response.ok) {
    throw new ApiError(describeProblem(outcome.response.status, outcome.error, knownFields));
  }
  return outcome.data as T;
}

/** A plain request with the token, for bodies openapi-fetch does not model (multipart uploads
 * are modelled; this is for endpoints that appear in a newer server than the schema). */
export async function rawRequest(
  tokens: TokenStore,
  url: string,
  init: RequestInit = {},
  knownFields: readonly string[] = [],
): Promise<Response> {
  const headers = new Headers(init.headers);
  const token = tokens.get();
  if (token) headers.set("Authorization", `Bearer ${token}`);
  let response: Response;
  try {
    response = await fetch(url, { ...init, headers });
  } catch {
    throw new ApiError(UNREACHABLE);
  }
  if (!response.ok) {
    let body: unknown = null;
    try {
      body = await response.json();
    } catch {
      /* not JSON */
    }
    throw new ApiError(describeProblem(response.status, body, knownFields));
  }
  return response;
}
