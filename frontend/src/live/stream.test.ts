import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import type { LiveStatus } from "../api/live";
import { update } from "./fixtures";
import { type ConnectionState, LiveStream, type SocketLike } from "./stream";

class FakeSocket implements SocketLike {
  onopen: ((ev: unknown) => void) | null = null;
  onmessage: ((ev: { data: unknown }) => void) | null = null;
  onclose: ((ev: { code: number; reason: string }) => void) | null = null;
  onerror: ((ev: unknown) => void) | null = null;
  closed: { code?: number; reason?: string } | null = null;
  constructor(readonly url: string) {}
  send(msg: unknown): void {
    this.onmessage?.({ data: JSON.stringify(msg) });
  }
  serverClose(code: number, reason = ""): void {
    this.onclose?.({ code, reason });
  }
  close(code?: number, reason?: string): void {
    this.closed = { code, reason };
  }
}

const hello = { type: "hello", session_id: 1, status: {} as LiveStatus, fs_hz: 100, update_hz: 30 };

function harness(options: { silenceMs?: number } = {}) {
  const sockets: FakeSocket[] = [];
  const states: ConnectionState[] = [];
  const details: string[] = [];
  const seqs: number[] = [];
  const events: string[] = [];
  const stream = new LiveStream(
    "ws://x/api/v1/live/1/stream",
    {
      state: (s, d) => {
        states.push(s);
        details.push(d);
      },
      update: (m) => seqs.push(m.seq),
      event: (m) => events.push(m.kind),
    },
    {
      socketFactory: (url) => {
        const s = new FakeSocket(url);
        sockets.push(s);
        return s;
      },
      backoffMs: [100, 200, 400],
      silenceMs: options.silenceMs ?? 5000,
    },
  );
  return { stream, sockets, states, details, seqs, events };
}

describe("LiveStream", () => {
  beforeEach(() => {
    vi.useFakeTimers();
  });
  afterEach(() => {
    vi.useRealTimers();
  });

  it("delivers updates in order and counts the ones the server dropped", () => {
    const h = harness();
    h.stream.start();
    const s = h.sockets[0];
    s.send(hello);
    expect(h.stream.state).toBe("open");
    for (const seq of [1, 2, 3, 7, 8]) s.send(update(seq, [seq / 100]));
    s.send({ type: "event", kind: "estop", message: "E-stop pressed.", t_s: 1 });
    s.onmessage?.({ data: "not json" });
    expect(h.seqs).toEqual([1, 2, 3, 7, 8]);
    expect(h.stream.stats.missed).toBe(3);
    expect(h.stream.stats.received).toBe(5);
    expect(h.events).toEqual(["estop"]);
  });

  it("reconnects with back-off after an abnormal close and skips the repeated update", () => {
    const h = harness();
    h.stream.start();
    h.sockets[0].send(hello);
    h.sockets[0].send(update(1, [0.01]));
    h.sockets[0].send(update(2, [0.02]));
    h.sockets[0].serverClose(1006);
    expect(h.stream.state).toBe("reconnecting");
    vi.advanceTimersByTime(99);
    expect(h.sockets.length).toBe(1);
    vi.advanceTimersByTime(1);
    expect(h.sockets.length).toBe(2);
    // The second attempt fails before its hello: the wait doubles.
    h.sockets[1].serverClose(1006);
    vi.advanceTimersByTime(199);
    expect(h.sockets.length).toBe(2);
    vi.advanceTimersByTime(1);
    expect(h.sockets.length).toBe(3);
    const s = h.sockets[2];
    s.send(hello);
    s.send(update(2, [0.02])); // the hub's latest update, sent first to a new viewer
    s.send(update(3, [0.03]));
    expect(h.seqs).toEqual([1, 2, 3]);
    expect(h.stream.stats).toMatchObject({ duplicates: 1, missed: 0, reconnects: 2 });
    // A successful hello resets the back-off.
    s.serverClose(1011);
    vi.advanceTimersByTime(100);
    expect(h.sockets.length).toBe(4);
    expect(h.states).toEqual(["connecting", "open", "reconnecting", "reconnecting", "reconnecting", "reconnecting", "open", "reconnecting", "reconnecting"]);
  });

  it("stops for good when the session ends (1000) or the server refuses (4xxx, 1008)", () => {
    const ended = harness();
    ended.stream.start();
    ended.sockets[0].send(hello);
    ended.sockets[0].serverClose(1000, "session stopped");
    vi.advanceTimersByTime(10_000);
    expect(ended.stream.state).toBe("ended");
    expect(ended.sockets.length).toBe(1);

    const refused = harness();
    refused.stream.start();
    refused.sockets[0].serverClose(4401, "sign in again");
    vi.advanceTimersByTime(10_000);
    expect(refused.stream.state).toBe("refused");
    expect(refused.sockets.length).toBe(1);

    // The server says why before it closes (1008, policy violation).
    const gone = harness();
    gone.stream.start();
    gone.sockets[0].send({ type: "error", message: "there is no running live session 7" });
    gone.sockets[0].serverClose(1008);
    expect(gone.stream.state).toBe("refused");
    expect(gone.details.at(-1)).toBe("there is no running live session 7");
    vi.advanceTimersByTime(10_000);
    expect(gone.sockets.length).toBe(1);
  });

  it("answers a refusal while streaming (its sign-in ended) with one new connection", () => {
    // the server checks the stream's sign-in again every 10 s: signed in anew in another tab,
    // the browser holds a newer cookie, and the stream went dark until a reload
    const h = harness();
    h.stream.start();
    h.sockets[0].send(hello);
    h.sockets[0].send({ type: "error", message: "the sign-in has ended" });
    h.sockets[0].serverClose(1008, "the sign-in has ended");
    expect(h.sockets.length).toBe(2); // at once
    h.sockets[1].send(hello);
    expect(h.stream.state).toBe("open");
    // refused again while streaming: once more; refused at the connect: for good
    h.sockets[1].serverClose(1008, "the sign-in has ended");
    expect(h.sockets.length).toBe(3);
    h.sockets[2].send({ type: "error", message: "sign in (or give an API token as ?token=) to watch a live session" });
    h.sockets[2].serverClose(1008);
    vi.advanceTimersByTime(10_000);
    expect(h.sockets.length).toBe(3);
    expect(h.stream.state).toBe("refused");
    expect(h.details.at(-1)).toBe("sign in (or give an API token as ?token=) to watch a live session");
  });

  it("drops a silent connection and reconnects", () => {
    const h = harness({ silenceMs: 1000 });
    h.stream.start();
    h.sockets[0].send(hello);
    vi.advanceTimersByTime(1500);
    expect(h.sockets[0].closed).not.toBeNull();
    expect(h.stream.state).toBe("reconnecting");
    vi.advanceTimersByTime(100);
    expect(h.sockets.length).toBe(2);
  });

  it("closes without reconnecting when the viewer leaves", () => {
    const h = harness();
    h.stream.start();
    h.sockets[0].send(hello);
    h.stream.close();
    expect(h.sockets[0].closed).toEqual({ code: 1000, reason: "viewer left" });
    vi.advanceTimersByTime(10_000);
    expect(h.sockets.length).toBe(1);
    expect(h.stream.state).toBe("closed");
  });
});
