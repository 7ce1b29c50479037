// The live session: charts of the raw signal with the tremor estimate, the frequency, the
// tremor power, the amplitude and (with FES) the pulse width, redrawn every frame; the current
// figures in large type; trials, recording, FES and the device's state; the e-stop, always on
// screen and on the Esc key; the 3D arm.

import { useCallback, useEffect, useMemo, useRef, useState } from "preact/hooks";
import { ApiError, get } from "../api/client";
import { type EventMessage, live, type LiveResult, type LiveStatus, streamUrl, type UpdateMessage } from "../api/live";
import type { Patient, User } from "../api/types";
import { colour } from "../charts/palette";
import { Arm3D } from "../components/Arm3D";
import { EstopButton } from "../components/EstopButton";
import { Alert, Choice, ErrorBox, Figure, Legend, Loading, useLoad } from "../components/ui";
import { num } from "../lib/format";
import { type LiveChartDef, LiveCharts, type Marker } from "../live/charts";
import { LiveData } from "../live/data";
import { estopSentence, keepKeyboardFocus, onEstop, rememberSessions, UNCONFIRMED_ADVICE } from "../live/estop";
import { FpsMeter, LatencyMeter } from "../live/stats";
import { type ConnectionState, LiveStream } from "../live/stream";
import { href } from "../router";
import { CountersPanel, FesPanel, RecordPanel, ResultPanel, TrialPanel } from "./LiveControls";

const WINDOWS_S = [5, 10, 30];
const BUFFER_S = 35;
const STATUS_POLL_MS = 1000;

interface Figures {
  frequency_hz: number | null;
  amplitude: number | null;
  tremor_power: number | null;
  pulse_width_us: number | null;
}

/** Numbers the benchmark and the e2e tests read (window.__tremorlabLive). */
export interface LiveDiagnostics {
  fps: number;
  draws: number;
  latencyP95Ms: number;
  latencyMedianMs: number;
  latencySamples: number[];
  /** Forget the latency samples so far (the benchmark measures a window). */
  resetLatency: () => void;
  received: number;
  missed: number;
  points: number;
  state: ConnectionState;
  lastFrequencyHz: number | null;
}

declare global {
  interface Window {
    __tremorlabLive?: LiveDiagnostics;
  }
}

function chartDefs(unit: string, clinicalUnit: string, power: string, withPulse: boolean): LiveChartDef[] {
  const defs: LiveChartDef[] = [
    {
      key: "signal",
      title: "Signal and tremor estimate",
      unit,
      series: [
        { field: "raw", label: "raw", colour: colour("series-raw"), width: 1.25 },
        { field: "s_t", label: "tremor estimate", colour: colour("series-tremor"), width: 2 },
      ],
      minSpan: unit === "deg/s" ? 10 : 0.1,
      zero: false,
      height: 170,
    },
    { key: "frequency", title: "Tremor frequency", unit: "Hz", series: [{ field: "frequency_hz", label: "frequency", colour: colour("series-frequency"), width: 2 }], minSpan: 2, zero: true, height: 120 },
    { key: "power", title: "Tracker power P (a pure sine's: A²/4)", unit: power, series: [{ field: "tremor_power", label: "power", colour: colour("series-power"), width: 2 }], minSpan: 1e-4, zero: true, height: 120 },
    {
      key: "amplitude",
      title: "Tremor amplitude",
      unit: clinicalUnit,
      series: [{ field: "amplitude_clinical", label: "amplitude", colour: colour("series-amplitude"), width: 2 }],
      minSpan: clinicalUnit === "deg" ? 1 : 0.1,
      zero: true,
      height: 120,
    },
  ];
  if (withPulse)
    defs.push({ key: "pulse", title: "Flexor pulse width", unit: "µs", series: [{ field: "pulse_width_us", label: "pulse width", colour: colour("series-pulse"), width: 2 }], minSpan: 50, zero: true, height: 120 });
  return defs;
}

function ChartStack({
  defs,
  data,
  windowS,
  markers,
  fps,
  latency,
  onDraw,
}: {
  defs: LiveChartDef[];
  data: () => LiveData;
  windowS: () => number;
  markers: () => Marker[];
  fps: FpsMeter;
  latency: LatencyMeter;
  onDraw: () => void;
}) {
  const refs = useRef<(HTMLDivElement | null)[]>([]);
  useEffect(() => {
    const els = refs.current.slice(0, defs.length).filter((e): e is HTMLDivElement => e !== null);
    const charts = new LiveCharts(defs, els, { data, windowS, markers, fps, latency, onDraw });
    return () => charts.destroy();
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [defs]);
  return (
    <>
      {defs.map((d, i) => (
        <div key={d.key} class="live-chart">
          <h3 class="chart-title">
            {d.title} <span class="unit">{d.unit}</span>
          </h3>
          <div
            ref={(el) => {
              refs.current[i] = el;
            }}
            class="chart" role="img" aria-label={`${d.title} over the last seconds, live`} data-testid={`chart-${d.key}`} />
          {d.series.length > 1 ? <Legend items={d.series.map((s) => ({ label: s.label, colour: s.colour }))} /> : null}
        </div>
      ))}
    </>
  );
}

export function LivePage({ id, user, showArm = true }: { id: number; user: User; showArm?: boolean }) {
  const writer = user.role !== "viewer";
  const first = useLoad(() => live.status(id), [id]);
  const [status, setStatus] = useState<LiveStatus | null>(null);
  const [result, setResult] = useState<LiveResult | null>(null);
  const [conn, setConn] = useState<{ state: ConnectionState; detail: string }>({ state: "connecting", detail: "" });
  const [figures, setFigures] = useState<Figures>({ frequency_hz: null, amplitude: null, tremor_power: null, pulse_width_us: null });
  const [live_, setLive] = useState<UpdateMessage["status"] | null>(null);
  const [counters, setCounters] = useState<UpdateMessage["counters"] | null>(null);
  const [events, setEvents] = useState<EventMessage[]>([]);
  const [windowS, setWindowS] = useState(10);
  const [estopNotice, setEstopNotice] = useState<string | null>(null);
  const [saving, setSaving] = useState(false); // this page's stop sent, not answered yet
  const [, setTick] = useState(0);
  const narrow = useMedia("(max-width: 1000px)");

  const dataRef = useRef<LiveData>(new LiveData(LiveData.capacityFor(BUFFER_S, 100)));
  const windowRef = useRef(windowS);
  windowRef.current = windowS;
  const markersRef = useRef<Marker[]>([]);
  const fps = useMemo(() => new FpsMeter(), [id]);
  const latency = useMemo(() => new LatencyMeter(), [id]);
  const streamRef = useRef<LiveStream | null>(null);
  const lastFigures = useRef(0);
  const lastFrequency = useRef<number | null>(null);
  const recordingOffset = useRef(0);
  const drawsRef = useRef(0);

  const s = status ?? first.data ?? null;
  // A status the server has just given (an answer to a control, the e-stop, a new stream's
  // hello) is newer than the last update's: it wins until the next update arrives. Without
  // this, a stream that stopped delivering kept the bar at "stimulation armed" after an e-stop.
  const statusEpoch = useRef(0); // counts the statuses applied (a poll's older answer loses)
  const applyStatus = useCallback((next: LiveStatus) => {
    statusEpoch.current += 1;
    setStatus(next);
    setLive(null);
  }, []);
  const patient = useLoad((signal) => (s?.patient_id ? get<Patient>(`patients/${s.patient_id}`, signal) : Promise.resolve(undefined)), [s?.patient_id]);

  useEffect(() => {
    if (first.data) setStatus(first.data);
  }, [first.data]);
  const signalUnit = dataRef.current.clinical.signalUnit || s?.channel?.unit || "";
  const clinicalUnitName = dataRef.current.clinical.unit;
  const powerUnit = s?.channel?.unit ? `(${s.channel.unit})²` : "unit²";
  const withPulse = Boolean(s?.fes);
  const defs = useMemo(() => chartDefs(signalUnit, clinicalUnitName, powerUnit, withPulse), [signalUnit, clinicalUnitName, powerUnit, withPulse]);
  // The status again every second while the session runs: the updates carry the figures and
  // the states, not the recording's duration and samples, the time stimulated or the viewers
  // (a session in its own process counts none), which otherwise stood still at whatever the
  // last control's answer said. An answer that another status overtook meanwhile (an e-stop's)
  // is dropped, so that it cannot bring back an older state.
  const finished = Boolean(result) || conn.state === "ended";
  useEffect(() => {
    if (finished) return undefined;
    let stopped = false;
    let timer: ReturnType<typeof setTimeout> | undefined;
    const poll = async () => {
      const epoch = statusEpoch.current;
      try {
        const next = await live.status(id);
        if (!stopped && statusEpoch.current === epoch) applyStatus(next);
      } catch {
        // the stream and the next poll say more; the e-stop does not depend on this
      }
      if (!stopped) timer = setTimeout(poll, STATUS_POLL_MS);
    };
    timer = setTimeout(poll, STATUS_POLL_MS);
    return () => {
      stopped = true;
      clearTimeout(timer);
    };
  }, [id, finished, applyStatus]);
  useEffect(() => rememberSessions([id]), [id]);
  useEffect(() => keepKeyboardFocus(), []);
  // armed again (released and enabled after an e-stop): what that e-stop did is history
  const fesArmed = status?.fes?.state === "armed";
  useEffect(() => {
    if (fesArmed) setEstopNotice(null);
  }, [fesArmed]);
  useEffect(
    () =>
      onEstop((r) => {
        if (!r.sessions.includes(id)) return;
        setEstopNotice(estopSentence(r, id));
        // the e-stop's own answer at once (the stop listener answers while the main port is
        // busy: the page had kept "stimulation armed" for as long as the server stalled)
        const answer = r.answers?.[id] as LiveStatus | undefined;
        if (answer && typeof answer === "object" && "fes" in answer && "session_id" in answer) applyStatus(answer);
        live.status(id).then(applyStatus, () => undefined);
      }),
    [id, applyStatus],
  );

  // Trial markers from the status. Trials are timed in the recording (s from its first
  // sample); the charts in the session's device time: the offset between the two is the
  // device time of the newest point minus the recording's duration when a status arrives.
  useEffect(() => {
    if (!s) return;
    const newest = dataRef.current.t.last();
    const recorded = s.recording?.duration_s ?? 0;
    if (Number.isFinite(newest) && recorded > 0) recordingOffset.current = newest - recorded;
    const at = (t: number) => t + recordingOffset.current;
    const m: Marker[] = [];
    const trials = [...s.trials, ...(s.trial && !s.trials.some((t) => t.index === s.trial!.index) ? [s.trial] : [])];
    for (const t of trials) {
      m.push({ t_s: at(t.start_s), label: `${t.index}: ${t.task}, ${t.condition}`, kind: "start" });
      if (t.end_s !== null && t.end_s !== undefined) m.push({ t_s: at(t.end_s), label: "", kind: "end" });
    }
    markersRef.current = [...m, ...markersRef.current.filter((x) => x.kind === "event")];
  }, [s]);

  // The stream.
  useEffect(() => {
    const stream = new LiveStream(streamUrl(id), {
      state: (state, detail) => setConn({ state, detail }),
      hello: (msg) => {
        applyStatus(msg.status);
        const unit = msg.status.channel?.unit ?? null;
        const d = dataRef.current;
        const capacity = LiveData.capacityFor(BUFFER_S, msg.fs_hz, msg.update_hz);
        if ((unit && d.clinical.signalUnit !== unitFor(unit)) || d.t.capacity < capacity) {
          dataRef.current = new LiveData(Math.max(capacity, d.t.capacity), unit);
          setTick((t) => t + 1);
        }
      },
      update: (msg) => {
        // The tracked channel's unit is known once the tracker has chosen it.
        const unit = msg.channel?.unit ?? null;
        if (unit && dataRef.current.clinical.signalUnit !== unitFor(unit)) {
          dataRef.current = new LiveData(dataRef.current.t.capacity, unit);
          setTick((t) => t + 1);
        }
        dataRef.current.push(msg, performance.now());
        // only an update with new samples says how late they are: while no frame arrives (the
        // IMU lost) updates repeat the last frame's time, and counted, a 10 s outage read as a
        // "sensor to screen" p95 of 11 s once it was over
        if (msg.frame_host_unix_s !== null && msg.frame_host_unix_s !== undefined && msg.t_s.length > 0) latency.received(msg.frame_host_unix_s);
        const l = msg.latest ?? {};
        lastFrequency.current = l.frequency_hz ?? null;
        const now = performance.now();
        if (now - lastFigures.current > 200) {
          lastFigures.current = now;
          const f = l.frequency_hz ?? null;
          const a = l.amplitude ?? null;
          const amp = l.amplitude_deg ?? (a !== null && f !== null ? dataRef.current.clinical.convert(a, f) : null);
          setFigures({ frequency_hz: f, amplitude: Number.isFinite(amp) ? amp : null, tremor_power: l.tremor_power ?? null, pulse_width_us: l.pulse_width_us ?? null });
          setLive(msg.status);
          setCounters(msg.counters);
        }
      },
      event: (msg) => {
        setEvents((e) => [msg, ...e].slice(0, 50));
        if (msg.kind !== "source_lost" && msg.kind !== "source_resumed") live.status(id).then(applyStatus, () => undefined);
        markersRef.current = [...markersRef.current, ...(msg.kind === "estop" || msg.kind === "stimulation_stopped" ? [{ t_s: msg.t_s, label: msg.kind === "estop" ? "e-stop" : "stim. stopped", kind: "event" as const }] : [])];
      },
    });
    streamRef.current = stream;
    const diagnostics: LiveDiagnostics = {
      get fps() {
        return fps.fps();
      },
      get draws() {
        return drawsRef.current;
      },
      get latencyP95Ms() {
        return latency.p95();
      },
      get latencyMedianMs() {
        return latency.median();
      },
      get latencySamples() {
        return latency.samples;
      },
      resetLatency: () => latency.reset(),
      get received() {
        return stream.stats.received;
      },
      get missed() {
        return stream.stats.missed;
      },
      get points() {
        return dataRef.current.points;
      },
      get state() {
        return stream.state;
      },
      get lastFrequencyHz() {
        return lastFrequency.current;
      },
    };
    window.__tremorlabLive = diagnostics;
    stream.start();
    return () => {
      stream.close();
      if (window.__tremorlabLive === diagnostics) delete window.__tremorlabLive;
    };
  }, [id]);

  // Until the first status arrives (a busy server) or when it could not be read (other than
  // "no such live session"), the session may be running: its e-stop stays on screen.
  const waitingBar = (
    <div class="live-bar" role="region" aria-label="Live session status and emergency stop">
      <div class="inner">
        <span class="title">Live session {id}</span>
        <span style={{ flex: 1 }} />
        <EstopButton sessions={[id]} large />
      </div>
    </div>
  );
  if (first.error && !status) {
    return (
      <>
        {first.error instanceof ApiError && first.error.status === 404 ? null : waitingBar}
        <main id="main">
          <ErrorBox error={first.error} />
          <p>
            <a href={href({ page: "session", id })}>Open the stored session {id}</a>.
          </p>
        </main>
      </>
    );
  }
  if (!s) {
    return (
      <>
        {waitingBar}
        <main id="main">
          <Loading what="Connecting to the live session" />
        </main>
      </>
    );
  }
  const data = dataRef.current;
  const unit = signalUnit;
  const ended = finished;
  const state = ended ? (result?.state ?? (saving ? "stopping" : "completed")) : (live_?.state ?? s.state);
  const source = live_?.source ?? s.source.state;
  const fesState = live_?.fes ?? s.fes?.state ?? null;
  const stopReason = live_?.stop_reason ?? s.fes?.stop_reason ?? "";
  // The clinician's own "Disable FES" is not a fault: it is said without the red banner.
  const stopRequested = fesState === "stopped" && (live_?.stop_requested ?? s.fes?.stop_requested ?? false);
  // the stimulator did not acknowledge the stop (the line to it cut): its own watchdog ends
  // the output; the clinician must know (before, this looked like any e-stop)
  const stopUnconfirmed = (fesState === "stopped" || fesState === "estopped") && (live_?.stop_confirmed ?? s.fes?.stop_confirmed) === false;
  const sourceLost = source === "lost" || source === "stale";
  // The figures keep the last values the stream gave: say when they are no longer live (they
  // stood in large type, as if measured, through a lost sensor and after the stop).
  const figuresStale = sourceLost
    ? `Last values before the sensor stopped (${source}): not live.`
    : ended
      ? "Values when the session stopped."
      : conn.state === "reconnecting"
        ? "Last values before the connection was lost: not live."
        : null;
  // On a tablet the recording and stimulation controls come right under the figures.
  const controls = (
    <>
      {result ? <ResultPanel result={result} /> : null}
      <RecordPanel
        status={s}
        writer={writer}
        onStatus={applyStatus}
        onResult={(r) => {
          setResult(r);
          applyStatus(r);
        }}
        onStopping={setSaving}
      />
      <FesPanel status={s} writer={writer} onStatus={applyStatus} />
    </>
  );
  return (
    <>
      <div class="live-bar" role="region" aria-label="Live session status and emergency stop">
        <div class="inner">
          <span class="title">
            Live session {s.session_id}
            {patient.data ? (
              <>
                {" · "}
                <a href={href({ page: "patient", id: patient.data.id })}>{patient.data.code}</a>
              </>
            ) : null}
          </span>
          <span class={`badge ${state === "recording" ? "rec" : state === "previewing" ? "warn" : "neutral"}`} data-testid="live-state">
            {state === "recording" ? "● recording" : state}
          </span>
          <span class={`badge ${source === "streaming" ? "ok" : sourceLost ? "danger" : "neutral"}`} data-testid="source-state">
            source {source}
          </span>
          {fesState ? (
            <span class={`badge ${fesState === "armed" ? "ok" : fesState === "disarmed" || stopRequested ? "neutral" : "danger"}`}>
              stimulation {fesState === "estopped" ? "e-stopped" : stopRequested ? "off" : fesState}
            </span>
          ) : null}
          <span style={{ flex: 1 }} />
          <EstopButton sessions={[s.session_id]} large />
        </div>
      </div>
      <main id="main">
        {conn.state === "reconnecting" ? <Alert kind="warn">{conn.detail || "Connection lost: reconnecting…"}</Alert> : null}
        {conn.state === "ended" && saving && !result ? (
          <Alert kind="info" live>
            Stopping: the recording is being saved and the trials' reports made…
          </Alert>
        ) : conn.state === "ended" ? (
          <Alert kind="info">The session has ended. {result ? null : <a href={href({ page: "session", id: s.session_id })}>Open the stored session</a>}</Alert>
        ) : null}
        {conn.state === "refused" ? <Alert kind="error">{conn.detail}</Alert> : null}
        {sourceLost ? (
          <Alert kind="error">
            The sensor stopped sending data ({source}). {s.fes ? "Stimulation is stopped while the data are stale." : ""}
          </Alert>
        ) : null}
        {s.source.rate_warning ? (
          <Alert kind="warn">
            <span data-testid="rate-warning">{s.source.rate_warning}</span>{" "}
            {s.source.rate_advice ?? "Stop, and start a session at the device's rate."}
          </Alert>
        ) : null}
        {stopRequested ? (
          <Alert kind="info">
            <strong data-testid="stimulation-off">Stimulation off</strong>
            {stopReason ? `: ${stopReason}.` : "."} Enable FES to stimulate again.
          </Alert>
        ) : fesState === "stopped" || fesState === "estopped" ? (
          <Alert kind="error">
            <strong data-testid="stimulation-stopped">Stimulation stopped</strong>
            {fesState === "estopped" ? " by the e-stop (latched until released)." : stopReason ? `: ${stopReason.replace(/\.$/, "")}.` : "."}
            {stopUnconfirmed ? <span data-testid="stop-unconfirmed"> But {UNCONFIRMED_ADVICE}</span> : null}
          </Alert>
        ) : null}
        {estopNotice ? <Alert kind={estopNotice.startsWith("E-stop FAILED") || estopNotice.startsWith("E-stop NOT CONFIRMED") ? "error" : "ok"} live>{estopNotice}</Alert> : null}
        <div class="grid sidebar">
          <div>
            <section class="card" aria-labelledby="figures-title">
              <h2 id="figures-title" class="visually-hidden">
                Current figures
              </h2>
              <div class={`figures${figuresStale ? " stale" : ""}`}>
                <Figure label="Frequency" value={figures.frequency_hz === null || !Number.isFinite(figures.frequency_hz) ? "–" : figures.frequency_hz.toFixed(2)} unit="Hz" testId="fig-frequency" />
                <Figure label="Amplitude" value={num(figures.amplitude, 3)} unit={data.clinical.unit} testId="fig-amplitude" />
                <Figure label="Tracker power P" value={num(figures.tremor_power, 3)} unit={powerUnit} note="Σ(a²+b²)/4: half a report's band power" testId="fig-power" />
                {withPulse ? <Figure label="Pulse width" value={num(figures.pulse_width_us, 3)} unit="µs" testId="fig-pulse" /> : null}
              </div>
              {figuresStale ? (
                <p class="small muted" data-testid="figures-stale" style={{ margin: "0.5rem 0 0" }}>
                  {figuresStale}
                </p>
              ) : null}
            </section>
            {narrow ? (
              <div class="controls-row">
                {controls}
              </div>
            ) : null}
            <section class="card" aria-labelledby="charts-title">
              <div class="row" style={{ justifyContent: "space-between", marginBottom: "0.25rem" }}>
                <h2 id="charts-title" style={{ margin: 0 }}>
                  Live signals
                </h2>
                <div class="row small">
                  <span id="live-window">Window</span>
                  <Choice labelledBy="live-window" value={windowS} options={WINDOWS_S} onChange={setWindowS} text={(w) => `${w} s`} small />
                </div>
              </div>
              <ChartStack
                key={`${data.t.capacity}-${unit}-${withPulse}`}
                defs={defs}
                data={() => dataRef.current}
                windowS={() => windowRef.current}
                markers={() => markersRef.current}
                fps={fps}
                latency={latency}
                onDraw={() => (drawsRef.current += 1)}
              />
            </section>
            {showArm ? (
              <section class="card" aria-labelledby="arm-title">
                <h2 id="arm-title">3D arm</h2>
                <Arm3D target={{ show: "live", session_id: s.session_id }} canSteer={writer} title="3D arm following the tracked tremor" pauseOnSoftware />
              </section>
            ) : null}
            {events.length ? (
              <section class="card" aria-labelledby="events-title">
                <h2 id="events-title">
                  Events <span class="muted small">(s from the session's start, as on the charts)</span>
                </h2>
                <ul class="marker-list" aria-live="polite">
                  {events.map((e, i) => (
                    <li key={`${e.t_s}-${i}`}>
                      <span class="tabular">{e.t_s.toFixed(1)} s</span> · {e.message}
                    </li>
                  ))}
                </ul>
              </section>
            ) : null}
          </div>
          <aside>
            {narrow ? null : controls}
            <TrialPanel status={s} writer={writer} onStatus={applyStatus} />
            <CountersPanel
              counters={{ ...(counters ?? s.counters), viewers: s.counters.viewers }}
              display={{ fps: fps.fps(), p95: latency.p95(), missed: streamRef.current?.stats.missed ?? 0, reconnects: streamRef.current?.stats.reconnects ?? 0 }}
            />
          </aside>
        </div>
      </main>
    </>
  );
}

/** Whether a media query matches, kept up to date. */
function useMedia(query: string): boolean {
  const [matches, setMatches] = useState(() => window.matchMedia(query).matches);
  useEffect(() => {
    const list = window.matchMedia(query);
    const onChange = () => setMatches(list.matches);
    list.addEventListener("change", onChange);
    return () => list.removeEventListener("change", onChange);
  }, [query]);
  return matches;
}

function unitFor(channelUnit: string | null): string {
  return new LiveData(1, channelUnit).clinical.signalUnit;
}
