// The REST client: JSON in and out, the session cookie sent by the browser, the CSRF token
// (from the readable `tremorlab_csrf` cookie) on every change, and one error type whose message
// is the server's sentence.

export const API = "/api/v1";
const CSRF_COOKIE = "tremorlab_csrf";
const SAFE = new Set(["GET", "HEAD", "OPTIONS"]);

/** An API answer other than 2xx: the status and the server's one-sentence `detail`. */
export class ApiError extends Error {
  readonly status: number;
  constructor(status: number, message: string) {
    super(message);
    this.status = status;
    this.name = "ApiError";
  }
}

type Listener = (detail: string) => void;
const expiredListeners = new Set<Listener>();

/** Called with the server's sentence when a request answers 401 (the session expired or ended). */
export function onSessionExpired(listener: Listener): () => void {
  expiredListeners.add(listener);
  return () => expiredListeners.delete(listener);
}

export function readCookie(name: string, cookies: string = document.cookie): string | null {
  for (const part of cookies.split(";")) {
    const [key, ...rest] = part.trim().split("=");
    if (key === name) return decodeURIComponent(rest.join("="));
  }
  return null;
}

export function csrfToken(): string | null {
  return readCookie(CSRF_COOKIE);
}

/** The sentence to show for an error answer: the server's `detail`, else the status text. */
export function detailOf(status: number, body: unknown, statusText = ""): string {
  if (body && typeof body === "object" && "detail" in body) {
    const detail = (body as { detail: unknown }).detail;
    if (typeof detail === "string" && detail) return detail;
  }
  if (status === 0) return "The server did not answer: check that TremorLab is running.";
  return `The server answered ${status}${statusText ? ` ${statusText}` : ""}.`;
}

export interface RequestOptions {
  method?: string;
  body?: unknown;
  /** Do not raise the session-expired signal on 401 (sign-in itself). */
  anonymous?: boolean;
  signal?: AbortSignal;
  /** Send the cookies to another origin too (the stop listener's port). */
  credentials?: RequestCredentials;
  /** More request headers (a stop key). */
  headers?: Record<string, string>;
}

/** A JSON request to the API (`path` below /api/v1, absolute from `/`, or a whole URL). */
export async function request<T>(path: string, options: RequestOptions = {}): Promise<T> {
  const method = options.method ?? (options.body === undefined ? "GET" : "POST");
  const headers: Record<string, string> = { Accept: "application/json", ...options.headers };
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  if (!SAFE.has(method)) {
    const token = csrfToken();
    if (token) headers["X-CSRF-Token"] = token;
  }
  let response: Response;
  try {
    response = await fetch(path.startsWith("/") || /^https?:\/\//.test(path) ? path : `${API}/${path}`, {
      method,
      headers,
      body: options.body === undefined ? undefined : JSON.stringify(options.body),
      credentials: options.credentials ?? "same-origin",
      signal: options.signal,
    });
  } catch (err) {
    if ((err as Error).name === "AbortError") throw err;
    throw new ApiError(0, detailOf(0, null));
  }
  if (response.status === 204) return undefined as T;
  const text = await response.text();
  let body: unknown = null;
  try {
    body = text ? JSON.parse(text) : null;
  } catch {
    body = null;
  }
  if (!response.ok) {
    const detail = detailOf(response.status, body, response.statusText);
    if (response.status === 401 && !options.anonymous) expiredListeners.forEach((l) => l(detail));
    throw new ApiError(response.status, detail);
  }
  return body as T;
}

export const get = <T>(path: string, signal?: AbortSignal) => request<T>(path, { signal });
export const post = <T>(path: string, body: unknown = {}) => request<T>(path, { method: "POST", body });
export const put = <T>(path: string, body: unknown) => request<T>(path, { method: "PUT", body });
export const patch = <T>(path: string, body: unknown) => request<T>(path, { method: "PATCH", body });

/** Query string of the defined values (`?q=PD&limit=50`), or "". */
export function query(params: Record<string, string | number | boolean | null | undefined>): string {
  const parts = Object.entries(params)
    .filter(([, v]) => v !== undefined && v !== null && v !== "")
    .map(([k, v]) => `${encodeURIComponent(k)}=${encodeURIComponent(String(v))}`);
  return parts.length ? `?${parts.join("&")}` : "";
}

export interface UploadProgress {
  loaded: number;
  total: number | null;
}

/**
 * Upload a form with XMLHttpRequest (fetch cannot report upload progress). Resolves with the
 * JSON answer; rejects with an ApiError carrying the server's validation sentence.
 */
export function upload<T>(
  path: string,
  form: FormData,
  onProgress: (p: UploadProgress) => void,
  makeXhr: () => XMLHttpRequest = () => new XMLHttpRequest(),
): { promise: Promise<T>; abort: () => void } {
  const xhr = makeXhr();
  const promise = new Promise<T>((resolve, reject) => {
    xhr.open("POST", path.startsWith("/") ? path : `${API}/${path}`);
    xhr.withCredentials = true;
    xhr.setRequestHeader("Accept", "application/json");
    const token = csrfToken();
    if (token) xhr.setRequestHeader("X-CSRF-Token", token);
    xhr.upload.onprogress = (e) => onProgress({ loaded: e.loaded, total: e.lengthComputable ? e.total : null });
    xhr.onload = () => {
      let body: unknown = null;
      try {
        body = xhr.responseText ? JSON.parse(xhr.responseText) : null;
      } catch {
        body = null;
      }
      if (xhr.status >= 200 && xhr.status < 300) resolve(body as T);
      else {
        const detail = detailOf(xhr.status, body, xhr.statusText);
        if (xhr.status === 401) expiredListeners.forEach((l) => l(detail));
        reject(new ApiError(xhr.status, detail));
      }
    };
    xhr.onerror = () => reject(new ApiError(0, detailOf(0, null)));
    xhr.onabort = () => reject(new ApiError(0, "The upload was cancelled."));
    xhr.send(form);
  });
  return { promise, abort: () => xhr.abort() };
}
