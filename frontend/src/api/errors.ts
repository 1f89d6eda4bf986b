/** API errors as an operator reads them: one sentence, and per-field messages for forms.
 *
 * The server answers 4xx with `{"detail": "<one sentence>"}`; request validation (422) adds
 * `errors`, FastAPI's list of `{loc, msg, type}`; core validation (also 422) names the field in
 * its sentence ("a_max must be above b_max"). */

export interface ApiProblem {
  status: number; // 0: the server could not be reached
  message: string;
  /** field name (dotted path below the body, e.g. "flow.discharge") → message */
  fields: Record<string, string>;
}

interface ValidationItem {
  loc?: unknown[];
  msg?: unknown;
}

function isRecord(x: unknown): x is Record<string, unknown> {
  return typeof x === "object" && x !== null && !Array.isArray(x);
}

/** The dotted field path of a FastAPI `loc`, without the leading "body"/"query"/"path". */
export function fieldPath(loc: unknown[]): string {
  const parts = loc.map(String);
  if (["body", "query", "path", "header", "form"].includes(parts[0] ?? "")) parts.shift();
  return parts.join(".");
}

/** Which of `known` fields a core sentence is about: the first one named as a whole word.
 * An entry "word=field" files sentences naming `word` under `field` (e.g. the grid-size
 * error says "resolution", the field is resolution_m). */
export function fieldNamedIn(sentence: string, known: readonly string[]): string | null {
  let best: { field: string; at: number } | null = null;
  for (const entry of known) {
    const [word, field] = entry.includes("=") ? (entry.split("=", 2) as [string, string]) : [entry, entry];
    const re = new RegExp(`(^|[^A-Za-z0-9_])${word.replace(/[.*+?^${}()|[\]\\]/g, "\\$&")}($|[^A-Za-z0-9_])`);
    const m = re.exec(sentence);
    if (m && (best === null || m.index < best.at)) best = { field, at: m.index };
  }
  return best?.field ?? null;
}

export function describeProblem(status: number, body: unknown, knownFields: readonly string[] = []): ApiProblem {
  const detail = isRecord(body) ? body.detail : undefined;
  const fields: Record<string, string> = {};
  let message: string;
  if (typeof detail === "string") message = detail;
  else if (Array.isArray(detail)) message = detail.map((d: ValidationItem) => String(d?.msg ?? d)).join("; ");
  else if (typeof body === "string" && body.trim()) message = body.trim().slice(0, 300);
  else message = `the server answered ${status}`;

  const items = isRecord(body) && Array.isArray(body.errors) ? body.errors : Array.isArray(detail) ? detail : [];
  for (const item of items as ValidationItem[]) {
    if (!isRecord(item) || !Array.isArray(item.loc)) continue;
    const path = fieldPath(item.loc);
    if (path && !(path in fields)) fields[path] = String(item.msg ?? "invalid");
  }
  if ((status === 422 || status === 409) && Object.keys(fields).length === 0) {
    const named = fieldNamedIn(message, knownFields);
    if (named) fields[named] = message;
  }
  if (status === 401) message = `Not signed in: ${message}. Paste an operator token (driftnav token create).`;
  else if (status === 403) message = `Not allowed with this token: ${message}.`;
  else if (status === 413) message = `Too large: ${message}`;
  else if (status >= 500) message = `Server error (${status}): ${message}`;
  return { status, message, fields };
}

export const UNREACHABLE: ApiProblem = {
  status: 0,
  message: "Cannot reach the driftnav server; check that it is running and try again.",
  fields: {},
};

export class ApiError extends Error {
  constructor(readonly problem: ApiProblem) {
    super(problem.message);
    this.name = "ApiError";
  }
  get status(): number {
    return this.problem.status;
  }
}

/** The problem behind anything thrown by an API call. */
export function problemOf(err: unknown): ApiProblem {
  if (err instanceof ApiError) return err.problem;
  if (err instanceof TypeError) return UNREACHABLE;
  return { status: -1, message: err instanceof Error ? err.message : String(err), fields: {} };
}
