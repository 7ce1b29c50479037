// The live stream's connection (docs/live.md): parse hello/update/event messages, drop repeats,
// count missed updates from sequence gaps, reconnect with back-off after an abnormal close,
// and stop for good when the server ends the stream (code 1000: the session stopped) or
// refuses it (policy and application codes).

import type { EventMessage, HelloMessage, StreamMessage, UpdateMessage } from "../api/live";

/** The part of WebSocket the stream uses (a fake one in tests). */
export interface SocketLike {
  onopen: ((ev: unknown) => void) | null;
  onmessage: ((ev: { data: unknown }) => void) | null;
  onclose: ((ev: { code: number; reason: string }) => void) | null;
  onerror: ((ev: unknown) => void) | null;
  close(code?: number, reason?: string): void;
}

export type ConnectionState = "connecting" | "open" | "reconnecting" | "ended" | "refused" | "closed";

export interface StreamHandlers {
  hello?: (msg: HelloMessage) => void;
  update?: (msg: UpdateMessage) => void;
  event?: (msg: EventMessage) => void;
  state?: (state: ConnectionState, detail: string) => void;
}

export interface StreamOptions {
  socketFactory?: (url: string) => SocketLike;
  /** Waits before the 1st, 2nd, ... reconnection attempt, ms (the last repeats). */
  backoffMs?: number[];
  /** Reconnect when an open stream has been silent this long, ms (a half-open connection). */
  silenceMs?: number;
}

export interface StreamStats {
  received: number;
  missed: number;
  duplicates: number;
  reconnects: number;
  lastSeq: number | null;
}

const NORMAL_CLOSE = 1000;
const POLICY_VIOLATION = 1008;
const ABNORMAL_CLOSE = 1006;

export class LiveStream {
  private socket: SocketLike | null = null;
  private attempt = 0;
  private retryTimer: ReturnType<typeof setTimeout> | null = null;
  private silenceTimer: ReturnType<typeof setInterval> | null = null;
  private lastMessageAt = 0;
  private wanted = false;
  /** The server's sentence before it refused the stream. */
  private refusal = "";
  /** The connection now open has said hello: a refusal then is the server's re-check of the
   * sign-in it opened with (docs/live.md), which a sign-in since (another tab) may answer. */
  private helloed = false;
  private readonly factory: (url: string) => SocketLike;
  private readonly backoffMs: number[];
  private readonly silenceMs: number;
  state: ConnectionState = "closed";
  readonly stats: StreamStats = { received: 0, missed: 0, duplicates: 0, reconnects: 0, lastSeq: null };

  constructor(
    private readonly url: string,
    private readonly handlers: StreamHandlers,
    options: StreamOptions = {},
  ) {
    this.factory = options.socketFactory ?? ((u) => new WebSocket(u) as unknown as SocketLike);
    this.backoffMs = options.backoffMs ?? [500, 1000, 2000, 4000];
    this.silenceMs = options.silenceMs ?? 5000;
  }

  start(): void {
    this.wanted = true;
    this.connect("connecting");
    this.silenceTimer = setInterval(() => this.checkSilence(), Math.max(250, this.silenceMs / 4));
  }

  /** Leave (the page closes): no reconnection. */
  close(): void {
    this.wanted = false;
    if (this.retryTimer !== null) clearTimeout(this.retryTimer);
    if (this.silenceTimer !== null) clearInterval(this.silenceTimer);
    this.retryTimer = this.silenceTimer = null;
    const socket = this.socket;
    this.socket = null;
    if (socket) {
      socket.onclose = socket.onmessage = socket.onerror = socket.onopen = null;
      socket.close(NORMAL_CLOSE, "viewer left");
    }
    this.setState("closed", "");
  }

  private setState(state: ConnectionState, detail: string): void {
    this.state = state;
    this.handlers.state?.(state, detail);
  }

  private connect(state: ConnectionState): void {
    this.setState(state, state === "reconnecting" ? "Connection lost: reconnecting…" : "Connecting…");
    const socket = this.factory(this.url);
    this.socket = socket;
    this.lastMessageAt = Date.now();
    socket.onmessage = (ev) => this.onMessage(ev.data);
    socket.onclose = (ev) => this.onClose(socket, ev.code, ev.reason);
    socket.onerror = () => undefined; // a close follows every error
  }

  private onMessage(data: unknown): void {
    this.lastMessageAt = Date.now();
    let msg: StreamMessage;
    try {
      msg = JSON.parse(String(data)) as StreamMessage;
    } catch {
      return; // not ours to show; the next message will do
    }
    if (msg.type === "hello") {
      this.attempt = 0;
      this.helloed = true;
      this.setState("open", "");
      this.handlers.hello?.(msg);
    } else if (msg.type === "update") {
      const last = this.stats.lastSeq;
      if (last !== null && msg.seq <= last) {
        // After a reconnection the hub first sends its latest update again.
        this.stats.duplicates += 1;
        return;
      }
      if (last !== null && msg.seq > last + 1) this.stats.missed += msg.seq - last - 1;
      this.stats.lastSeq = msg.seq;
      this.stats.received += 1;
      this.handlers.update?.(msg);
    } else if (msg.type === "event") {
      this.handlers.event?.(msg);
    } else if (msg.type === "error") {
      this.refusal = msg.message;
    }
  }

  private onClose(socket: SocketLike, code: number, reason: string): void {
    if (socket !== this.socket) return;
    this.socket = null;
    if (!this.wanted) return;
    if (code === NORMAL_CLOSE) {
      this.wanted = false;
      this.setState("ended", reason || "The session has ended.");
      return;
    }
    const wasOpen = this.helloed;
    this.helloed = false;
    if (code === POLICY_VIOLATION && wasOpen) {
      // refused while it streamed: the sign-in it was opened with has ended, but the browser
      // may hold a newer one (signed in again in another tab): once more, at once; a refusal
      // at the connect is the last word
      this.refusal = "";
      this.stats.reconnects += 1;
      this.connect("reconnecting");
      return;
    }
    if (code === POLICY_VIOLATION || (code >= 4000 && code < 5000)) {
      this.wanted = false;
      this.setState("refused", this.refusal || reason || `The server refused the stream (code ${code}).`);
      return;
    }
    const wait = this.backoffMs[Math.min(this.attempt, this.backoffMs.length - 1)];
    this.attempt += 1;
    this.setState("reconnecting", "Connection lost: reconnecting…");
    this.retryTimer = setTimeout(() => {
      this.retryTimer = null;
      if (!this.wanted) return;
      this.stats.reconnects += 1;
      this.connect("reconnecting");
    }, wait);
  }

  private checkSilence(): void {
    if (this.state !== "open" || !this.socket) return;
    if (Date.now() - this.lastMessageAt > this.silenceMs) {
      // A silent connection is as good as lost: drop it and reconnect (1006: abnormal closure).
      const socket = this.socket;
      socket.onclose = socket.onmessage = socket.onerror = socket.onopen = null;
      socket.close();
      this.onClose(socket, ABNORMAL_CLOSE, "");
    }
  }
}
