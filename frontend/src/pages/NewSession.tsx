// A new live session: the patient, the source (a discovered serial port or the virtual
// patient), protocol and rate, side and task, optional FES limits; then a check that data
// flow (frames arriving at about the expected rate) before recording starts.

import { useEffect, useRef, useState } from "preact/hooks";
import { get, query } from "../api/client";
import { type FesConfig, live, type LiveStart, type LiveStatus, type Sources } from "../api/live";
import { type Page, type Patient, type Side, SIDES, type Task, TASKS, type User } from "../api/types";
import { Alert, ErrorBox, Loading, PageHead, useAction, useLoad } from "../components/ui";
import { num } from "../lib/format";
import { href, navigate } from "../router";

export interface FlowCheck {
  streaming: boolean;
  frames: number;
  measuredHz: number | null;
  checksumFailures: number;
  ok: boolean;
  sentence: string;
}

/**
 * Whether data flow: the source streams and frames keep arriving at 70% or more of the rate
 * asked for, over two status polls `dtS` seconds apart. The rate is the good frames counted
 * (one sample each), not the tracked `samples`: those stay at 0 while the principal axis is
 * chosen and then jump by the frames held meanwhile (the check said "198 Hz of the 100 Hz
 * expected"), and they count missing samples too.
 */
export function flowCheck(before: LiveStatus | null, after: LiveStatus, dtS: number): FlowCheck {
  const frames = after.counters.frames_good;
  const streaming = after.source.state === "streaming";
  const measuredHz = before && dtS > 0 ? (frames - before.counters.frames_good) / dtS : null;
  const expected = after.source.rate_hz;
  const rateOk = measuredHz !== null && expected > 0 && measuredHz >= 0.7 * expected;
  const ok = streaming && frames > 0 && rateOk;
  let sentence: string;
  if (after.source.state === "connecting") sentence = "Opening the source…";
  else if (after.source.state === "lost" || after.source.state === "closed") sentence = `The source is ${after.source.state}: check the cable and the port.`;
  else if (!frames) sentence = "The port is open but no valid frame has arrived: check the protocol and the baud rate.";
  else if (measuredHz === null) sentence = "Frames are arriving; measuring the rate…";
  else if (!rateOk) sentence = `Frames arrive at ${num(measuredHz, 3)} Hz, below the ${num(expected, 4)} Hz expected.`;
  else sentence = `Data flow: ${num(measuredHz, 3)} Hz of the ${num(expected, 4)} Hz expected.`;
  return { streaming, frames, measuredHz, checksumFailures: after.counters.checksum_failures, ok, sentence };
}

export function NewSession({ patientId, user }: { patientId: number | null; user: User }) {
  const patients = useLoad((signal) => get<Page<Patient>>(`patients${query({ limit: 500 })}`, signal), []);
  const sources = useLoad<Sources>(() => live.sources(), []);
  const [patient, setPatient] = useState(patientId ? String(patientId) : "");
  const [source, setSource] = useState("virtual");
  const [protocol, setProtocol] = useState("tlb");
  const [rate, setRate] = useState("100");
  const [baud, setBaud] = useState("");
  const [tremorHz, setTremorHz] = useState("5");
  const [side, setSide] = useState<Side>("right");
  const [task, setTask] = useState<Task>("postural");
  const [channel, setChannel] = useState("");
  const [useFes, setUseFes] = useState(false);
  const [stimPort, setStimPort] = useState("");
  const [fes, setFes] = useState({ flexor_ma: "20", extensor_ma: "20", pw_min: "100", pw_max: "300", frequency_hz: "30" });
  const [invalid, setInvalid] = useState<string | null>(null);
  const [started, setStarted] = useState<LiveStatus | null>(null);

  useEffect(() => {
    const protocols = sources.data?.protocols;
    if (protocols?.length && !protocols.includes(protocol)) setProtocol(protocols[0]);
  }, [sources.data]);

  const start = useAction(async (body: LiveStart) => setStarted(await live.start(body)));

  if (user.role === "viewer") {
    return (
      <main id="main">
        <PageHead title="New live session" />
        <Alert kind="info">Viewers can watch live sessions but not start them.</Alert>
      </main>
    );
  }
  if (started) return <FlowCheckPanel status={started} />;

  function submit(e: Event) {
    e.preventDefault();
    const rateHz = Number(rate);
    if (!patient) return setInvalid("Choose the patient.");
    if (source === "virtual" && !(rateHz >= 100 && rateHz <= 1000)) return setInvalid("The virtual patient samples at 100 to 1000 Hz.");
    if (!(rateHz >= 10 && rateHz <= 2000)) return setInvalid("The rate must be between 10 and 2000 Hz.");
    const simulatedHz = Number(tremorHz);
    if (source === "virtual" && !(simulatedHz >= 3 && simulatedHz <= 12)) return setInvalid("The simulated tremor must be between 3 and 12 Hz.");
    const limits = [fes.flexor_ma, fes.extensor_ma, fes.pw_min, fes.pw_max].map(Number);
    if (useFes && (limits.some((v) => !(v > 0)) || limits[2] >= limits[3])) return setInvalid("FES needs positive currents and a minimum pulse width below the maximum.");
    const stimulationHz = Number(fes.frequency_hz);
    if (useFes && !(stimulationHz >= 10 && stimulationHz <= 100)) return setInvalid("The stimulation frequency must be between 10 and 100 Hz.");
    setInvalid(null);
    const fesConfig: FesConfig | null = useFes
      ? { current_ma: [limits[0], limits[1]], pw_min_us: [limits[2], limits[2]], pw_max_us: [limits[3], limits[3]], frequency_hz: stimulationHz }
      : null;
    const body: LiveStart = {
      patient_id: Number(patient),
      source:
        source === "virtual"
          ? { kind: "virtual", protocol, rate_hz: rateHz, tremor_hz: simulatedHz }
          : { kind: "serial", port: source, protocol, rate_hz: rateHz, ...(baud ? { baud: Number(baud) } : {}), ...(useFes && stimPort ? { stimulator_port: stimPort } : {}) },
      channel: channel.trim() || null,
      task,
      side,
      fes: fesConfig,
      notes: "",
    };
    void start.run(body);
  }

  const ports = sources.data?.ports ?? [];
  return (
    <main id="main">
      <PageHead title="New live session" sub="Data flow is checked before anything is recorded." />
      <form class="card" onSubmit={submit} aria-labelledby="new-session-title">
        <h2 id="new-session-title" class="visually-hidden">
          Session settings
        </h2>
        {invalid ? <Alert kind="error">{invalid}</Alert> : null}
        <ErrorBox error={start.error} />
        <div class="fields">
          <div class="field">
            <label for="ns-patient">Patient</label>
            <select id="ns-patient" value={patient} onChange={(e) => setPatient(e.currentTarget.value)} required>
              <option value="">Choose…</option>
              {patients.data?.items.map((p) => (
                <option key={p.id} value={String(p.id)}>
                  {p.code}
                </option>
              ))}
            </select>
          </div>
          <div class="field">
            <label for="ns-task">Task</label>
            <select id="ns-task" value={task} onChange={(e) => setTask(e.currentTarget.value as Task)}>
              {TASKS.map((t) => (
                <option key={t}>{t}</option>
              ))}
            </select>
          </div>
          <div class="field">
            <label for="ns-side">Side</label>
            <select id="ns-side" value={side} onChange={(e) => setSide(e.currentTarget.value as Side)}>
              {SIDES.map((s) => (
                <option key={s}>{s}</option>
              ))}
            </select>
          </div>
        </div>
        <fieldset>
          <legend>Sensor</legend>
          <ErrorBox error={sources.error} />
          {sources.loading ? <Loading what="Looking for serial ports" /> : null}
          {sources.data?.virtual !== false ? (
            <div class="choice">
              <input type="radio" id="src-virtual" name="source" value="virtual" checked={source === "virtual"} onChange={() => setSource("virtual")} />
              <label for="src-virtual">Virtual patient (a simulated wrist with tremor, for training and tests)</label>
            </div>
          ) : null}
          {ports.map((p, i) => (
            <div class="choice" key={p.path}>
              <input type="radio" id={`src-port-${i}`} name="source" value={p.path} checked={source === p.path} onChange={() => setSource(p.path)} />
              <label for={`src-port-${i}`}>
                <span class="mono">{p.path}</span> {p.description && p.description !== "n/a" ? `· ${p.description}` : ""} {p.serial_number ? `· S/N ${p.serial_number}` : ""}
              </label>
            </div>
          ))}
          {sources.data && !ports.length ? <p class="muted small">No serial port found.</p> : null}
          <div class="row" style={{ marginBottom: "0.75rem" }}>
            <button type="button" onClick={sources.reload}>
              Look for ports again
            </button>
          </div>
          <div class="fields">
            <div class="field">
              <label for="ns-protocol">Protocol</label>
              <select id="ns-protocol" value={protocol} onChange={(e) => setProtocol(e.currentTarget.value)}>
                {(sources.data?.protocols ?? ["tlb", "csv", "witmotion"]).map((p) => (
                  <option key={p}>{p}</option>
                ))}
              </select>
            </div>
            <div class="field">
              <label for="ns-rate">Rate (Hz)</label>
              <input id="ns-rate" inputMode="decimal" value={rate} onInput={(e) => setRate(e.currentTarget.value)} />
            </div>
            {source === "virtual" ? (
              <div class="field">
                <label for="ns-tremor">Simulated tremor (Hz)</label>
                <input id="ns-tremor" inputMode="decimal" value={tremorHz} onInput={(e) => setTremorHz(e.currentTarget.value)} />
                <div class="hint">The virtual patient's tremor frequency.</div>
              </div>
            ) : null}
            {source !== "virtual" ? (
              <div class="field">
                <label for="ns-baud">Baud rate</label>
                <input id="ns-baud" inputMode="numeric" value={baud} onInput={(e) => setBaud(e.currentTarget.value)} placeholder="protocol default" />
              </div>
            ) : null}
            <div class="field">
              <label for="ns-channel">Channel to track</label>
              <input id="ns-channel" value={channel} onInput={(e) => setChannel(e.currentTarget.value)} placeholder="principal tremor axis" spellcheck={false} />
              <div class="hint">Empty: the gyroscope's principal tremor axis.</div>
            </div>
          </div>
        </fieldset>
        <fieldset>
          <legend>Stimulation (FES)</legend>
          <div class="choice">
            <input type="checkbox" id="ns-fes" checked={useFes} onChange={(e) => setUseFes(e.currentTarget.checked)} />
            <label for="ns-fes">Closed-loop FES available ({source === "virtual" ? "an emulated stimulator" : "a ScienceMode2 stimulator"}); it starts disabled. The pulse widths are the patient's comfort range.</label>
          </div>
          {useFes ? (
            <div class="fields">
              {source !== "virtual" ? (
                <div class="field">
                  <label for="ns-stim-port">Stimulator port</label>
                  <select id="ns-stim-port" value={stimPort} onChange={(e) => setStimPort(e.currentTarget.value)}>
                    <option value="">Choose…</option>
                    {ports
                      .filter((p) => p.path !== source)
                      .map((p) => (
                        <option key={p.path} value={p.path}>
                          {p.path}
                        </option>
                      ))}
                  </select>
                </div>
              ) : null}
              <div class="field">
                <label for="ns-flexor">Flexor current (mA)</label>
                <input id="ns-flexor" inputMode="decimal" value={fes.flexor_ma} onInput={(e) => setFes({ ...fes, flexor_ma: e.currentTarget.value })} />
              </div>
              <div class="field">
                <label for="ns-extensor">Extensor current (mA)</label>
                <input id="ns-extensor" inputMode="decimal" value={fes.extensor_ma} onInput={(e) => setFes({ ...fes, extensor_ma: e.currentTarget.value })} />
              </div>
              <div class="field">
                <label for="ns-pwmin">Pulse width, min (µs)</label>
                <input id="ns-pwmin" inputMode="decimal" value={fes.pw_min} onInput={(e) => setFes({ ...fes, pw_min: e.currentTarget.value })} />
              </div>
              <div class="field">
                <label for="ns-pwmax">Pulse width, max (µs)</label>
                <input id="ns-pwmax" inputMode="decimal" value={fes.pw_max} onInput={(e) => setFes({ ...fes, pw_max: e.currentTarget.value })} />
              </div>
              <div class="field">
                <label for="ns-fes-hz">Stimulation frequency (Hz)</label>
                <input id="ns-fes-hz" inputMode="decimal" value={fes.frequency_hz} onInput={(e) => setFes({ ...fes, frequency_hz: e.currentTarget.value })} />
              </div>
            </div>
          ) : null}
        </fieldset>
        <button class="primary" type="submit" disabled={start.busy}>
          {start.busy ? "Starting…" : "Connect and check the data"}
        </button>
      </form>
    </main>
  );
}

function FlowCheckPanel({ status }: { status: LiveStatus }) {
  const [current, setCurrent] = useState(status);
  const [check, setCheck] = useState<FlowCheck>(() => flowCheck(null, status, 0));
  const previous = useRef<{ at: number; status: LiveStatus } | null>(null);
  const record = useAction(async () => {
    await live.record(status.session_id);
    navigate({ page: "live", id: status.session_id });
  });
  const cancel = useAction(async () => {
    await live.stop(status.session_id);
    navigate({ page: "patient", id: status.patient_id });
  });
  useEffect(() => {
    let stopped = false;
    let timer: ReturnType<typeof setTimeout> | undefined;
    const poll = async () => {
      try {
        const s = await live.status(status.session_id);
        const now = performance.now();
        if (stopped) return;
        const before = previous.current;
        setCheck(flowCheck(before?.status ?? null, s, before ? (now - before.at) / 1000 : 0));
        // Measure the rate over about a second (the counters move in steps).
        if (!before || now - before.at > 900) previous.current = { at: now, status: s };
        setCurrent(s);
      } catch {
        // keep polling: a transient error is shown by the state not moving
      }
      if (!stopped) timer = setTimeout(poll, 500);
    };
    void poll();
    return () => {
      stopped = true;
      clearTimeout(timer);
    };
  }, [status.session_id]);
  return (
    <main id="main">
      <PageHead title="Checking the data" sub={`Session ${status.session_id}: ${current.source.kind === "virtual" ? "virtual patient" : current.source.port} · ${current.source.protocol} at ${num(current.source.rate_hz, 4)} Hz`} />
      <section class="card" aria-labelledby="check-title">
        <h2 id="check-title">Before recording</h2>
        <Alert kind={check.ok ? "ok" : "warn"} live>
          <span data-testid="flow-check">{check.sentence}</span>
        </Alert>
        <dl class="facts" style={{ marginBottom: "1rem" }}>
          <dt>Source</dt>
          <dd>{current.source.state}</dd>
          <dt>Frames received</dt>
          <dd>{num(check.frames, 7)}</dd>
          <dt>Checksum failures</dt>
          <dd>{check.checksumFailures}</dd>
          <dt>Tracked channel</dt>
          <dd>{current.channel ? `${current.channel.name} (${current.channel.unit})` : "choosing the principal axis…"}</dd>
        </dl>
        <ErrorBox error={record.error || cancel.error} />
        <div class="row">
          <button type="button" class="primary" disabled={!check.ok || record.busy} onClick={() => void record.run()}>
            Start recording
          </button>
          <a class="button" href={href({ page: "live", id: status.session_id })}>
            Watch without recording
          </a>
          <button type="button" onClick={() => void cancel.run()} disabled={cancel.busy}>
            Cancel the session
          </button>
        </div>
      </section>
    </main>
  );
}
