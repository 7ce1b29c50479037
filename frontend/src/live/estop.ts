// The emergency stop, from anywhere: the Esc key or the red button sends POST .../estop to
// every live session this page knows of (the one shown, and any the header found running).
// E-stop is allowed to every signed-in user (docs/live.md). The key is caught in the capture
// phase, before any control can swallow it, and even while typing in a field.
//
// Each e-stop goes at once to the server's stop listener (its own port and process, which a
// busy server does not slow down) and to the main port; the first that answers counts, so a
// listener that is missing, blocked or refusing costs nothing.

import { ApiError } from "../api/client";
import { live } from "../api/live";

// The stop listener's origin, once looked up (the lookup needs the sign-in, so the tab keeps
// it in sessionStorage: after a reload on the sign-in screen its e-stops still go there too).
const LISTENER = "tremorlab.stopListener";
let listener: string | null = null;
let lookedUpAt = -Infinity; // Date.now() of the last lookup; without a listener, again after:
const LOOKUP_AGAIN_MS = 30_000; // (it starts a moment after the server; a lookup may fail)

/** Look up the stop listener (once the user is signed in); its origin, or null. */
export async function findStopListener(
  lookup: () => Promise<{ port: number | null }> = live.stopListener,
  location: { protocol: string; hostname: string } = window.location,
): Promise<string | null> {
  let answered = false;
  try {
    const { port } = await lookup();
    listener = port ? `${location.protocol}//${location.hostname}:${port}` : null;
    answered = true;
  } catch {
    listener = null; // a failed lookup (signed out, the server busy) leaves the kept one alone
  }
  try {
    if (answered && listener) globalThis.sessionStorage?.setItem(LISTENER, listener);
    else if (answered) globalThis.sessionStorage?.removeItem(LISTENER);
  } catch {
    // storage refused: the page keeps its copy (until a reload)
  }
  return listener;
}

/** The stop listener's origin: the one looked up, else the one this tab kept (or null). */
export function stopListenerOrigin(): string | null {
  if (listener) return listener;
  try {
    const kept = globalThis.sessionStorage?.getItem(LISTENER) ?? null;
    return kept && /^https?:\/\/[^/]+$/.test(kept) ? kept : null;
  } catch {
    return null;
  }
}

// Stop keys (docs/live.md): while signed in, the page takes for each running session it knows
// of a key that stops it without a sign-in, and keeps it for the tab (sessionStorage: a reload
// keeps it too). When the sign-in ends (8 h, a sign-out in another tab) the sign-in screen
// still has the e-stop and the Esc key for those sessions. A key can only stop, and only its
// session; the server forgets it when the session ends, and a 404 makes the page forget it.
const KEYS = "tremorlab.stopKeys";
const asking = new Set<number>();
// The page's own copy is what counts; sessionStorage keeps it across a reload of the tab. Every
// storage access is guarded: a browser that refuses site data (reading sessionStorage throws)
// or a full storage must never keep an e-stop from being sent, nor make the page ask for a key
// at every poll.
let keys: Record<string, string> | null = null;

/** The stop keys a storage holds (``{}`` when it cannot be read or holds something else). */
export function loadStopKeys(storage: () => Storage | undefined = () => globalThis.sessionStorage): Record<string, string> {
  try {
    const parsed = JSON.parse(storage()?.getItem(KEYS) ?? "{}") as unknown;
    if (!parsed || typeof parsed !== "object" || Array.isArray(parsed)) return {};
    return Object.fromEntries(Object.entries(parsed).filter(([id, key]) => /^\d+$/.test(id) && typeof key === "string"));
  } catch {
    return {};
  }
}

function held(): Record<string, string> {
  keys ??= loadStopKeys();
  return keys;
}

function save(next: Record<string, string>): void {
  keys = next;
  try {
    globalThis.sessionStorage?.setItem(KEYS, JSON.stringify(next));
  } catch {
    // storage full or refused: the page keeps its copy (until a reload)
  }
}

export function stopKey(id: number): string | undefined {
  return held()[String(id)];
}

/** The sessions this tab holds a stop key of. */
export function keyedSessions(): number[] {
  return Object.keys(held()).map(Number);
}

export function forgetStopKey(id: number): void {
  if (String(id) in held()) {
    const rest = { ...held() };
    delete rest[String(id)];
    save(rest);
  }
}

/** Forget the keys of every session but `running` (after a poll that listed all running). */
export function keepStopKeysOf(running: number[]): void {
  const keep = new Set(running.map(String));
  const all = held();
  const left = Object.fromEntries(Object.entries(all).filter(([id]) => keep.has(id)));
  if (Object.keys(left).length !== Object.keys(all).length) save(left);
}

/** Take a stop key of session `id` unless the tab has one (or is asking for one). Never
 * rejects: without a key the e-stop needs the sign-in, as it did. */
export async function takeStopKey(id: number, obtain: (id: number) => Promise<{ stop_key: string }> = live.stopKey): Promise<void> {
  if (stopKey(id) || asking.has(id)) return;
  asking.add(id);
  try {
    const { stop_key } = await obtain(id);
    save({ ...held(), [String(id)]: stop_key });
  } catch {
    // the session ended meanwhile, or the server is busy: asked again at the next poll
  } finally {
    asking.delete(id);
  }
}

/** One session's e-stop: to the stop listener (if known) and the main port at once (each with
 * the session's stop key, if the tab has one). Rejects only if both fail, with the main port's
 * error (its sentence is the server's). */
export async function sendEstop(
  id: number,
  main: (id: number) => Promise<unknown> = (id) => live.estop(id, stopKey(id)),
  toListener: (origin: string, id: number) => Promise<unknown> = (origin, id) => live.estopAt(origin, id, stopKey(id)),
): Promise<unknown> {
  const sent = [main(id)];
  const at = stopListenerOrigin();
  if (at) sent.push(toListener(at, id));
  try {
    return await Promise.any(sent);
  } catch (err) {
    throw (err as AggregateError).errors[0];
  }
}

export const ESTOP_KEY = "Escape";
export const ESTOP_KEY_LABEL = "Esc";

const known = new Set<number>();
type Listener = (result: EstopResult) => void;
const listeners = new Set<Listener>();

export interface EstopResult {
  sessions: number[];
  failed: { session: number; message: string }[];
  /** sessions the server no longer runs (404): nothing to stop; forgotten */
  ended: number[];
  /** sessions whose stimulator did not confirm the stop (its answer's fes.stop_confirmed is
   * false: the line to it is cut, say): its own watchdog ends the output, in 1.2 s */
  unconfirmed?: number[];
  /** each session's answer (its status after the e-stop), for a page to show at once: the
   * stop listener may answer while the main port is busy */
  answers?: Record<number, unknown>;
  at: number;
}

/** Said when a stimulator did not confirm an e-stop: what the clinician must do. */
export const UNCONFIRMED_ADVICE =
  "the stimulator did not confirm the stop. Its own watchdog ends the output within 1.2 s; if the patient still feels stimulation, switch the stimulator off or remove the electrodes.";

/** Whether an e-stop's sentence is an alarm (red): it failed, or was not confirmed. */
export function estopAlarming(r: EstopResult): boolean {
  return r.failed.length > 0 || (r.unconfirmed?.length ?? 0) > 0;
}

/** What an e-stop did, in one sentence: for session `id` (the live page), or for every
 * session it was sent to (the sign-in screen's strip). "E-stop FAILED" leads a failure, "E-stop
 * NOT CONFIRMED" a stop the stimulator did not confirm. */
export function estopSentence(r: EstopResult, id?: number): string {
  const time = new Date(r.at).toLocaleTimeString();
  const sent = `E-stop sent at ${time}.`;
  const unconfirmed = r.unconfirmed ?? [];
  if (id !== undefined) {
    const failed = r.failed.find((f) => f.session === id);
    if (failed) return `E-stop FAILED at ${time}: ${failed.message}`;
    if (unconfirmed.includes(id)) return `E-stop NOT CONFIRMED at ${time}: ${UNCONFIRMED_ADVICE}`;
    return r.ended.includes(id) ? "The session had already ended: nothing to stop." : sent;
  }
  if (r.failed.length) return `E-stop FAILED at ${time} for session ${r.failed.map((f) => `${f.session} (${f.message})`).join(", ")}.`;
  if (unconfirmed.length) return `E-stop NOT CONFIRMED at ${time} for session ${unconfirmed.join(", ")}: ${UNCONFIRMED_ADVICE}`;
  return r.ended.length === r.sessions.length ? `Session ${r.ended.join(", ")} had already ended: nothing to stop.` : sent;
}

/** Sessions the e-stop reaches; returns the function that forgets them. */
export function rememberSessions(ids: number[]): () => void {
  ids.forEach((id) => known.add(id));
  ids.forEach((id) => void takeStopKey(id));
  if (ids.length && !listener && Date.now() - lookedUpAt > LOOKUP_AGAIN_MS) {
    lookedUpAt = Date.now(); // ahead of any e-stop, so that pressing it never waits for it
    void findStopListener();
  }
  return () => ids.forEach((id) => known.delete(id));
}

/** The sessions the e-stop reaches: those the page shows or found running, and those the
 * tab holds a stop key of (after the sign-in ended, these alone). */
export function knownSessions(): number[] {
  return [...new Set([...known, ...keyedSessions()])];
}

export function onEstop(listener: Listener): () => void {
  listeners.add(listener);
  return () => listeners.delete(listener);
}

/** E-stop every known session (or `ids`), in parallel; tells the listeners how it went. */
export async function estop(
  ids: number[] = knownSessions(),
  send: (id: number) => Promise<unknown> = (id) => sendEstop(id),
): Promise<EstopResult> {
  const results = await Promise.allSettled(ids.map((id) => send(id)));
  const ended = results.flatMap((r, i) => (r.status === "rejected" && r.reason instanceof ApiError && r.reason.status === 404 ? [ids[i]] : []));
  ended.forEach((id) => {
    forgetStopKey(id); // the session has ended: its key with it
    known.delete(id);
  });
  const failed = results.flatMap((r, i) =>
    r.status === "rejected" && !ended.includes(ids[i]) ? [{ session: ids[i], message: (r.reason as Error)?.message ?? "no answer" }] : [],
  );
  const unconfirmed = results.flatMap((r, i) => (r.status === "fulfilled" && (r.value as { fes?: { stop_confirmed?: boolean } | null } | null)?.fes?.stop_confirmed === false ? [ids[i]] : []));
  const answers: Record<number, unknown> = {};
  results.forEach((r, i) => {
    if (r.status === "fulfilled" && r.value) answers[ids[i]] = r.value;
  });
  const result = { sessions: ids, failed, ended, unconfirmed, answers, at: Date.now() };
  listeners.forEach((l) => l(result));
  return result;
}

/** Listen for the e-stop key on `target` (the window); returns the remover. */
export function installEstopKey(target: Window = window, trigger: () => unknown = () => estop()): () => void {
  const onKey = (e: KeyboardEvent) => {
    if (e.key !== ESTOP_KEY || e.repeat || !knownSessions().length) return;
    e.preventDefault();
    void trigger();
  };
  target.addEventListener("keydown", onKey, { capture: true });
  return () => target.removeEventListener("keydown", onKey, { capture: true });
}

/**
 * Keep keyboard focus in this page: a click into the 3D view (a cross-origin iframe) would
 * take the keyboard, and with it the e-stop key, into the iframe. When the window loses focus
 * to an iframe, focus comes straight back (pointer dragging in the 3D view still works).
 */
export function keepKeyboardFocus(target: Window = window): () => void {
  const onBlur = () => {
    setTimeout(() => {
      const active = target.document.activeElement;
      if (active && active.tagName === "IFRAME") {
        (active as HTMLElement).blur();
        target.focus();
      }
    }, 0);
  };
  target.addEventListener("blur", onBlur);
  return () => target.removeEventListener("blur", onBlur);
}
