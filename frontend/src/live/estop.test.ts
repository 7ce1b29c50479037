// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import {
  estop,
  findStopListener,
  installEstopKey,
  knownSessions,
  onEstop,
  rememberSessions,
  sendEstop,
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
    // no listener (the lookup failed, or none runs): the main port alone
    expect(
      await findStopListener(async () => {
        throw new Error("offline");
      }, here),
    ).toBeNull();
    calls.length = 0;
    await expect(sendEstop(8, async (id) => calls.push(`main ${id}`), listener)).resolves.toBeDefined();
    expect(calls).toEqual(["main 8"]);
    expect(await findStopListener(async () => ({ port: null }), here)).toBeNull();
  });
});
