// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import { ApiError } from "../api/client";
import {
  estop,
  estopAlarming,
  estopSentence,
  findStopListener,
  forgetStopKey,
  installEstopKey,
  keepStopKeysOf,
  keyedSessions,
  knownSessions,
  loadStopKeys,
  onEstop,
  rememberSessions,
  sendEstop,
  stopKey,
  stopListenerOrigin,
  takeStopKey,
  UNCONFIRMED_ADVICE,
} from "./estop";

describe("e-stop", () => {
  let forget: (() => void)[] = [];
  afterEach(() => {
    forget.forEach((f) => f());
    forget = [];
  });

  it("stops every known session and reports the ones that failed", async () => {
    forget.push(rememberSessions([3, 4]));
    const sent: number[] = [];
    const seen: number[][] = [];
    forget.push(onEstop((r) => seen.push(r.sessions)));
    const result = await estop(knownSessions(), async (id) => {
      sent.push(id);
      if (id === 4) throw new Error("there is no live session 4");
    });
    expect(sent).toEqual([3, 4]);
    expect(result.failed).toEqual([{ session: 4, message: "there is no live session 4" }]);
    expect(seen).toEqual([[3, 4]]);
  });

  it("fires on Esc from anywhere, even a text field, once per press", () => {
    const trigger = vi.fn();
    forget.push(installEstopKey(window, trigger));
    const input = document.createElement("input");
    document.body.appendChild(input);
    input.focus();
    const press = (init: KeyboardEventInit) =>
      input.dispatchEvent(new KeyboardEvent("keydown", { bubbles: true, cancelable: true, ...init }));
    press({ key: "Escape" });
    expect(trigger).not.toHaveBeenCalled(); // no live session: nothing to stop
    forget.push(rememberSessions([9]));
    // A field that swallows the key in its own handler cannot stop the capture-phase listener.
    input.addEventListener("keydown", (e) => e.stopPropagation());
    press({ key: "Escape" });
    press({ key: "Escape", repeat: true });
    press({ key: "Enter" });
    expect(trigger).toHaveBeenCalledTimes(1);
  });

  it("sends each e-stop to the stop listener and the main port at once; one answer is enough", async () => {
    const here = { protocol: "http:", hostname: "clinic.local" };
    expect(await findStopListener(async () => ({ port: 8001 }), here)).toBe("http://clinic.local:8001");
    const calls: string[] = [];
    const main = async (id: number) => {
      calls.push(`main ${id}`);
      throw new Error("the database is unavailable at the moment");
    };
    const listener = async (origin: string, id: number) => calls.push(`${origin} ${id}`);
    await expect(sendEstop(7, main, listener)).resolves.toBeDefined();
    expect(calls).toEqual(["main 7", "http://clinic.local:8001 7"]);
    // both refuse: the main port's sentence is the one shown
    const refuse = async () => {
      throw new Error("listener: not known");
    };
    await expect(sendEstop(7, main, refuse)).rejects.toThrow("the database is unavailable");
    // a lookup that fails (signed out: it needs the sign-in; after a reload the page has only
    // what the tab kept) leaves the listener found before: e-stops still go there too
    expect(
      await findStopListener(async () => {
        throw new Error("sign in again");
      }, here),
    ).toBeNull();
    expect(stopListenerOrigin()).toBe("http://clinic.local:8001");
    calls.length = 0;
    await expect(sendEstop(8, async (id) => calls.push(`main ${id}`), listener)).resolves.toBeDefined();
    expect(calls).toEqual(["main 8", "http://clinic.local:8001 8"]);
    // the server says none runs: the main port alone
    expect(await findStopListener(async () => ({ port: null }), here)).toBeNull();
    expect(stopListenerOrigin()).toBeNull();
    calls.length = 0;
    await expect(sendEstop(9, async (id) => calls.push(`main ${id}`), listener)).resolves.toBeDefined();
    expect(calls).toEqual(["main 9"]);
  });

  it("sends the session's stop key to the stop listener as well as to the main port", async () => {
    keepStopKeysOf([]);
    await findStopListener(async () => ({ port: 8001 }), { protocol: "http:", hostname: "clinic.local" });
    await takeStopKey(12, async () => ({ stop_key: "key-12" }));
    const sent: { url: string; key: string | null }[] = [];
    const fetchStub = vi.fn(async (url: string, init: RequestInit) => {
      sent.push({ url, key: new Headers(init.headers).get("X-TremorLab-Stop-Key") });
      return new Response(JSON.stringify({ session_id: 12 }), { status: 200 });
    });
    vi.stubGlobal("fetch", fetchStub);
    try {
      await sendEstop(12);
    } finally {
      vi.unstubAllGlobals();
    }
    expect(sent).toEqual([
      { url: "/api/v1/live/sessions/12/estop", key: "key-12" },
      { url: "http://clinic.local:8001/api/v1/live/sessions/12/estop", key: "key-12" },
    ]);
    await findStopListener(async () => ({ port: null }), { protocol: "http:", hostname: "clinic.local" });
  });

  it("keeps a stop key per session for the tab, and forgets it when the session has ended", async () => {
    keepStopKeysOf([]);
    let asked = 0;
    const obtain = async (id: number) => {
      asked += 1;
      return { stop_key: `key-${id}` };
    };
    await Promise.all([takeStopKey(5, obtain), takeStopKey(5, obtain)]);
    await takeStopKey(5, obtain); // held: not asked again
    expect(asked).toBe(1);
    expect(stopKey(5)).toBe("key-5");
    await takeStopKey(6, async () => {
      throw new ApiError(404, "there is no running live session 6");
    }); // never rejects: the e-stop then needs the sign-in
    expect(stopKey(6)).toBeUndefined();
    await takeStopKey(7, obtain);
    // signed out: nothing remembered but the keys, and the e-stop reaches their sessions
    expect(keyedSessions().sort()).toEqual([5, 7]);
    expect(knownSessions().sort()).toEqual([5, 7]);
    const sent: number[] = [];
    const result = await estop(knownSessions(), async (id) => {
      sent.push(id);
      if (id === 7) throw new ApiError(404, "there is no running live session 7");
    });
    expect(sent.sort()).toEqual([5, 7]);
    expect(result.failed).toEqual([]); // an ended session is no failure ...
    expect(result.ended).toEqual([7]); // ... it is said, and its key forgotten
    expect(keyedSessions()).toEqual([5]);
    // a refusal is a failure, and the key stays
    const refused = await estop([5], async () => {
      throw new ApiError(401, "this stop key is not one of live session 5: sign in to stop it");
    });
    expect(refused.failed).toEqual([{ session: 5, message: "this stop key is not one of live session 5: sign in to stop it" }]);
    expect(stopKey(5)).toBe("key-5");
    // a poll listing the running sessions keeps only their keys
    await takeStopKey(8, obtain);
    keepStopKeysOf([8]);
    expect(keyedSessions()).toEqual([8]);
    forgetStopKey(8);
    expect(keyedSessions()).toEqual([]);
    // the tab's storage keeps them for a reload; a damaged or odd store is no key, not an error
    await takeStopKey(9, obtain);
    expect(loadStopKeys()).toEqual({ "9": "key-9" });
    sessionStorage.setItem("tremorlab.stopKeys", "{not json");
    expect(loadStopKeys()).toEqual({});
    sessionStorage.setItem("tremorlab.stopKeys", JSON.stringify({ "3": "k", x: "k", "4": 5 }));
    expect(loadStopKeys()).toEqual({ "3": "k" });
    expect(
      loadStopKeys(() => {
        throw new DOMException("site data blocked", "SecurityError");
      }),
    ).toEqual({});
    keepStopKeysOf([]);
  });

  it("a storage that refuses the key: the page keeps it, asks once, and the e-stop is sent", async () => {
    keepStopKeysOf([]);
    const refuse = vi.spyOn(Storage.prototype, "setItem").mockImplementation(() => {
      throw new DOMException("full", "QuotaExceededError");
    });
    let asked = 0;
    try {
      for (let i = 0; i < 5; i++)
        await takeStopKey(21, async () => {
          asked += 1;
          return { stop_key: "k21" };
        });
    } finally {
      refuse.mockRestore();
    }
    expect(asked).toBe(1);
    expect(stopKey(21)).toBe("k21");
    // reading the storage throws (site data blocked): nothing on the e-stop's path reads it
    const seen: string[] = [];
    const fetchSpy = vi.spyOn(globalThis, "fetch").mockImplementation(async (url) => {
      seen.push(String(url));
      return new Response("{}", { status: 200 });
    });
    const original = Object.getOwnPropertyDescriptor(globalThis, "sessionStorage");
    Object.defineProperty(globalThis, "sessionStorage", {
      configurable: true,
      get() {
        throw new DOMException("insecure", "SecurityError");
      },
    });
    try {
      await sendEstop(21);
      forgetStopKey(21); // and a write is refused quietly
    } finally {
      if (original) Object.defineProperty(globalThis, "sessionStorage", original);
      fetchSpy.mockRestore();
    }
    expect(seen).toContain("/api/v1/live/sessions/21/estop");
    expect(stopKey(21)).toBeUndefined();
  });

  it("sends the session's stop key with its e-stop to the main port", async () => {
    keepStopKeysOf([]);
    await takeStopKey(11, async () => ({ stop_key: "k11" }));
    const seen: { url: string; headers: Record<string, string> }[] = [];
    const fetchSpy = vi.spyOn(globalThis, "fetch").mockImplementation(async (url, init) => {
      seen.push({ url: String(url), headers: (init?.headers ?? {}) as Record<string, string> });
      return new Response(JSON.stringify({ session_id: 11 }), { status: 200 });
    });
    try {
      await sendEstop(11);
      await sendEstop(12); // no key: none sent
    } finally {
      fetchSpy.mockRestore();
    }
    const main = seen.filter((s) => s.url.startsWith("/api/v1/live/sessions/"));
    expect(main.map((s) => [s.url, s.headers["X-TremorLab-Stop-Key"]])).toEqual([
      ["/api/v1/live/sessions/11/estop", "k11"],
      ["/api/v1/live/sessions/12/estop", undefined],
    ]);
  });

  it("says what an e-stop did, for one session or for all it was sent to", () => {
    const at = Date.UTC(2026, 11, 24, 9, 0, 0);
    const time = new Date(at).toLocaleTimeString();
    const ok = { sessions: [3, 4], failed: [], ended: [], at };
    expect(estopSentence(ok, 3)).toBe(`E-stop sent at ${time}.`);
    expect(estopSentence(ok)).toBe(`E-stop sent at ${time}.`);
    const mixed = { sessions: [3, 4], failed: [{ session: 4, message: "no answer" }], ended: [3], at };
    expect(estopSentence(mixed, 4)).toBe(`E-stop FAILED at ${time}: no answer`);
    expect(estopSentence(mixed, 3)).toBe("The session had already ended: nothing to stop.");
    expect(estopSentence(mixed)).toBe(`E-stop FAILED at ${time} for session 4 (no answer).`);
    expect(estopSentence({ ...mixed, failed: [], ended: [3, 4] })).toBe("Session 3, 4 had already ended: nothing to stop.");
    expect(estopSentence({ ...mixed, failed: [] })).toBe(`E-stop sent at ${time}.`); // one of two ended
  });

  it("says, in red, an e-stop the stimulator did not confirm", async () => {
    // its answer's fes.stop_confirmed is false (the line to the stimulator cut): its own
    // watchdog ends the output. Before, this read as a plain "E-stop sent"
    const answers: Record<number, unknown> = { 5: { fes: { state: "estopped", stop_confirmed: false } }, 6: { fes: { state: "estopped", stop_confirmed: true } }, 7: { fes: null } };
    const r = await estop([5, 6, 7], async (id) => answers[id]);
    expect(r.unconfirmed).toEqual([5]);
    // each session's answer is kept, for the live page to show at once
    expect(r.answers).toEqual({ 5: answers[5], 6: answers[6], 7: answers[7] });
    expect(estopAlarming(r)).toBe(true);
    const time = new Date(r.at).toLocaleTimeString();
    expect(estopSentence(r, 5)).toBe(`E-stop NOT CONFIRMED at ${time}: ${UNCONFIRMED_ADVICE}`);
    expect(estopSentence(r, 6)).toBe(`E-stop sent at ${time}.`);
    expect(estopSentence(r)).toBe(`E-stop NOT CONFIRMED at ${time} for session 5: ${UNCONFIRMED_ADVICE}`);
    expect(UNCONFIRMED_ADVICE).toMatch(/switch the stimulator off or remove the electrodes/);
    const fine = await estop([6, 7], async (id) => answers[id]);
    expect(fine.unconfirmed).toEqual([]);
    expect(estopAlarming(fine)).toBe(false);
  });
});
