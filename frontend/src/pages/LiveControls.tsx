// The live page's panels: recording and trials, FES with the patient's limits, device counters.

import { Fragment } from "preact";
import { useEffect, useRef, useState } from "preact/hooks";
import { type Counters, live, type LiveResult, type LiveStatus } from "../api/live";
import { type Side, SIDES, type Task, TASKS } from "../api/types";
import { Alert, Choice, ErrorBox, useAction } from "../components/ui";
import { duration, num, pct } from "../lib/format";
import { href } from "../router";

export function RecordPanel({
  status,
  writer,
  onStatus,
  onResult,
  onStopping,
}: {
  status: LiveStatus;
  writer: boolean;
  onStatus: (s: LiveStatus) => void;
  onResult: (r: LiveResult) => void;
  /** Told when this page's stop is sent (true) and answered (false). */
  onStopping?: (busy: boolean) => void;
}) {
  const record = useAction(async () => onStatus(await live.record(status.session_id)));
  const stop = useAction(async () => {
    onStopping?.(true);
    try {
      onResult(await live.stop(status.session_id));
    } finally {
      onStopping?.(false);
    }
  });
  const [confirming, setConfirming] = useState(false);
  // The keyboard follows the confirmation: to "Keep going" (the safe answer: a second Enter
  // does not stop the recording), and back to the stop button when kept going. (The focus
  // was left on the page's body, and the confirmation was to be found by tabbing.)
  const stopRef = useRef<HTMLButtonElement>(null);
  const keepRef = useRef<HTMLButtonElement>(null);
  const asked = useRef(false);
  useEffect(() => {
    if (confirming) {
      asked.current = true;
      keepRef.current?.focus();
    } else if (asked.current) {
      asked.current = false;
      stopRef.current?.focus();
    }
  }, [confirming]);
  const recording = status.state === "recording";
  // The stop answers once the recording is stored and the trials' reports are made: until
  // then, say so (the session's own state said "completed" as soon as its stream closed).
  const saving = stop.busy || status.state === "stopping";
  const ended = status.state === "completed" || status.state === "failed" || saving;
  return (
    <section class="card" aria-labelledby="rec-panel-title">
      <h2 id="rec-panel-title">Recording</h2>
      <ErrorBox error={record.error || stop.error} />
      <p class="tabular" aria-live="polite">
        {recording ? (
          <>
            <span class="badge rec">● recording</span> {duration(status.recording?.duration_s ?? 0)} · {num(status.recording?.samples ?? 0, 6)} samples
          </>
        ) : saving ? (
          <span data-testid="saving">
            <span class="badge warn">stopping</span> Saving the recording and making the trials' reports…
          </span>
        ) : ended ? (
          <span class="badge neutral">{status.state}</span>
        ) : (
          <>
            <span class="badge warn">preview</span> Data flows; nothing is recorded yet.
          </>
        )}
      </p>
      {writer && !ended ? (
        <div class="row">
          {!recording ? (
            <button type="button" class="primary" onClick={() => void record.run()} aria-disabled={record.busy}>
              Start recording
            </button>
          ) : null}
          {confirming ? (
            <>
              <button type="button" class="danger" onClick={() => void stop.run()} aria-disabled={stop.busy}>
                {stop.busy ? "Stopping…" : recording ? "Yes, stop and save" : "Yes, end the preview"}
              </button>
              <button type="button" onClick={() => setConfirming(false)} ref={keepRef}>
                Keep going
              </button>
            </>
          ) : (
            <button type="button" onClick={() => setConfirming(true)} ref={stopRef}>
              {recording ? "Stop recording" : "End session"}
            </button>
          )}
        </div>
      ) : null}
    </section>
  );
}

const CONDITIONS = ["baseline", "fes", "tmd", "medication"];

export function TrialPanel({ status, writer, onStatus }: { status: LiveStatus; writer: boolean; onStatus: (s: LiveStatus) => void }) {
  const [task, setTask] = useState<Task>(status.trial?.task ?? "postural");
  const [side, setSide] = useState<Side>(status.trial?.side ?? "right");

  // The condition offered follows the stimulation (FES enabled: "fes"; off: "baseline") unless
  // the clinician typed another; it was set once, so a trial started after "Enable FES" was
  // stored as a baseline, and compared as one.
  const fesOn = Boolean(status.fes?.enabled);
  const [condition, setCondition] = useState(fesOn ? "fes" : "baseline");
  const lastFes = useRef(fesOn);
  useEffect(() => {
    if (lastFes.current === fesOn) return;
    lastFes.current = fesOn;
    setCondition((c) => (["", "baseline", "fes"].includes(c.trim()) ? (fesOn ? "fes" : "baseline") : c));
  }, [fesOn]);
  const start = useAction(async () => onStatus(await live.startTrial(status.session_id, { task, side, condition: condition.trim() || "baseline" })));
  const end = useAction(async () => onStatus(await live.endTrial(status.session_id)));
  const running = status.state === "recording" || status.state === "previewing";
  const active = running ? status.trial : null;
  // Trials are timed in the recording; the charts' and the events' times run from the
  // session's start (its preview included), seconds apart: say which is which.
  const clock = status.recording ? " into the recording" : "";
  return (
    <section class="card" aria-labelledby="trial-panel-title">
      <h2 id="trial-panel-title">Trials</h2>
      <ErrorBox error={start.error || end.error} />
      {active ? (
        <p>
          <span class="badge ok">trial {active.index}</span> {active.task}, {active.side ?? "–"}, {active.condition} since {num(active.start_s, 4)} s{clock}
        </p>
      ) : (
        <p class="muted">No trial running.</p>
      )}
      {writer && running ? (
        <>
          <div class="fields" style={{ gridTemplateColumns: "repeat(2, minmax(0, 1fr))" }}>
            <div class="field">
              <span class="field-label" id="trial-task">
                Task
              </span>
              <Choice labelledBy="trial-task" value={task} options={TASKS} onChange={setTask} small />
            </div>
            <div class="field">
              <span class="field-label" id="trial-side">
                Side
              </span>
              <Choice labelledBy="trial-side" value={side} options={SIDES} onChange={setSide} small />
            </div>
            <div class="field" style={{ gridColumn: "1 / -1" }}>
              <label for="trial-condition">Condition</label>
              <input id="trial-condition" list="trial-conditions" maxLength={64} value={condition} onInput={(e) => setCondition(e.currentTarget.value)} />
              <datalist id="trial-conditions">
                {CONDITIONS.map((c) => (
                  <option key={c} value={c} />
                ))}
              </datalist>
            </div>
          </div>
          <div class="row">
            <button type="button" class="primary" onClick={() => void start.run()} aria-disabled={start.busy}>
              {active ? "Next trial" : "Start trial"}
            </button>
            <button type="button" onClick={() => void (active ? end.run() : undefined)} aria-disabled={!active || end.busy}>
              End trial
            </button>
          </div>
        </>
      ) : null}
      {status.trials.length ? (
        <ul class="marker-list" style={{ marginTop: "0.75rem" }} aria-label="Trials so far">
          {status.trials.map((t) => (
            <li key={t.index}>
              {t.index}. {t.task}, {t.side ?? "–"}, {t.condition}: {num(t.start_s, 4)}–{t.end_s === null || t.end_s === undefined ? "…" : num(t.end_s, 4)} s
            </li>
          ))}
        </ul>
      ) : null}
      {status.trials.length && clock ? (
        <p class="small muted" style={{ margin: "0.5rem 0 0" }} data-testid="trials-clock">
          Trial times are seconds into the recording, as in the stored session; the charts and events count from the session's start.
        </p>
      ) : null}
    </section>
  );
}

export function FesPanel({ status, writer, onStatus }: { status: LiveStatus; writer: boolean; onStatus: (s: LiveStatus) => void }) {
  const fes = status.fes;
  const enable = useAction(async () => onStatus(await live.fesEnable(status.session_id)));
  const disable = useAction(async () => onStatus(await live.fesDisable(status.session_id)));
  const reset = useAction(async () => onStatus(await live.estopReset(status.session_id)));
  if (!fes) {
    return (
      <section class="card" aria-labelledby="fes-panel-title">
        <h2 id="fes-panel-title">Stimulation</h2>
        <p class="muted">This session has no stimulator: tracking only.</p>
      </section>
    );
  }
  // a stop the clinician asked for (Disable FES) is not a fault: no red
  const requested = fes.state === "stopped" && !!fes.stop_requested;
  const stopped = (fes.state === "stopped" || fes.state === "estopped") && !requested;
  const running = status.state === "recording" || status.state === "previewing";
  // Until the tracker has chosen the sensor's axis the session refuses FES (409): say so, and
  // wait, instead of offering a button that answers with "once the session says it is
  // tracking" (which the page did not say).
  const notTracking = running && status.tracking === false && !fes.enabled;
  return (
    <section class="card" aria-labelledby="fes-panel-title">
      <h2 id="fes-panel-title">
        Stimulation{" "}
        <span data-testid="fes-state" class={`badge ${fes.state === "armed" ? "ok" : stopped ? "danger" : "neutral"}`}>
          {fes.state === "estopped" ? "e-stopped" : requested ? "off" : fes.state}
        </span>
      </h2>
      <ErrorBox error={enable.error || disable.error || reset.error} />
      {fes.stop_reason && fes.state !== "estopped" && fes.state !== "armed" ? <Alert kind={stopped ? "error" : requested ? "info" : "warn"}>Stopped: {fes.stop_reason}</Alert> : null}
      <h3 class="small" style={{ marginBottom: "0.25rem" }}>
        The patient's limits (fixed for this session)
      </h3>
      <ul class="marker-list" aria-label="Stimulation limits per channel">
        {fes.limits.map((l) => (
          <li key={l.channel} class="tabular">
            Channel {l.channel}, {l.muscle}: {num(l.current_ma, 3)} mA, {num(l.pw_min_us, 4)}–{num(l.pw_max_us, 4)} µs
          </li>
        ))}
      </ul>
      <p class="small tabular" data-testid="fes-frequency">
        {num(fes.frequency_hz, 3)} Hz asked; the stimulator gives {num(fes.delivered_frequency_hz, 4)} Hz.
      </p>
      <p class="small muted" style={{ marginTop: "0.5rem" }}>
        Stimulated for {duration(fes.stimulation_s)} this session.
      </p>
      {notTracking && fes.state !== "estopped" ? (
        <p class="small muted" id="fes-waiting" data-testid="fes-waiting" role="status">
          The tracker is still choosing the sensor's axis (about two seconds after the data start): FES can be enabled once it tracks.
        </p>
      ) : null}
      {running ? (
        <div class="row">
          {fes.state === "estopped" ? (
            writer ? (
              <button type="button" onClick={() => void reset.run()} aria-disabled={reset.busy}>
                Release the e-stop
              </button>
            ) : null
          ) : fes.enabled ? (
            // Anyone watching may turn stimulation off (viewers included); only clinicians on.
            <button type="button" onClick={() => void disable.run()} aria-disabled={disable.busy}>
              Disable FES
            </button>
          ) : writer ? (
            <button type="button" class="primary" onClick={() => void (notTracking ? undefined : enable.run())} aria-disabled={enable.busy || notTracking} aria-describedby={notTracking ? "fes-waiting" : undefined}>
              Enable FES
            </button>
          ) : null}
        </div>
      ) : null}
    </section>
  );
}

export function CountersPanel({ counters, display }: { counters: Counters; display: { fps: number; p95: number; missed: number; reconnects: number } }) {
  const rows: [string, string][] = [
    ["Frames received", num(counters.frames_good, 7)],
    ["Checksum failures", String(counters.checksum_failures)],
    ["Resynchronisations", String(counters.resyncs)],
    ["Sequence gaps", String(counters.sequence_gaps)],
    ["Device restarts", String(counters.device_restarts ?? 0)],
    ["Missing samples", String(counters.missing_samples)],
    ["Missing, last second", pct(counters.missing_fraction_recent)],
    ["Viewers", counters.viewers === null ? "–" : String(counters.viewers)],
    ["Updates missed here", String(display.missed)],
    ["Reconnections", String(display.reconnects)],
    ["Display", `${display.fps.toFixed(0)} fps`],
    ["Sensor to screen, p95", Number.isFinite(display.p95) ? `${display.p95.toFixed(0)} ms` : "–"],
  ];
  return (
    <section class="card" aria-labelledby="counters-title">
      <h2 id="counters-title">Device</h2>
      <dl class="counters" data-testid="counters">
        {rows.map(([k, v]) => (
          <Fragment key={k}>
            <dt>{k}</dt>
            <dd>{v}</dd>
          </Fragment>
        ))}
      </dl>
    </section>
  );
}

export function ResultPanel({ result }: { result: LiveResult }) {
  return (
    <section class="card" aria-labelledby="result-title">
      <h2 id="result-title">Session saved</h2>
      <p>
        {result.recording_id ? <>Recording {result.recording_id} stored. </> : null}
        <a href={href({ page: "session", id: result.session_id })}>Open the session</a>.
      </p>
      {result.reports.length ? (
        <ul class="marker-list" aria-label="Reports of the trials">
          {result.reports.map((r) => (
            <li key={r.report_id}>
              <a href={href({ page: "report", id: r.report_id })}>
                Report of trial {r.trial_index} (report {r.report_id})
              </a>
            </li>
          ))}
        </ul>
      ) : (
        <p class="muted">No trial reports.</p>
      )}
      {result.attenuation.length ? (
        <>
          <h3 class="small" style={{ margin: "0.75rem 0 0.25rem" }} id="result-att">
            FES attenuation
          </h3>
          <ul class="marker-list" aria-labelledby="result-att" data-testid="result-attenuation">
            {result.attenuation.map((a) => (
              <li key={a.trial_index} class="tabular">
                Trial {a.trial_index} ({a.task}) against trial {a.baseline_trial_index}: attenuation {num(a.power_pct, 3)}% (tracker power),{" "}
                {num(a.spectral_pct, 3)}% (spectral)
                {a.notes?.length ? <span class="muted"> ({a.notes.join("; ")})</span> : null}
              </li>
            ))}
          </ul>
        </>
      ) : null}
      {result.notes?.length ? (
        <ul class="small muted" style={{ marginTop: "0.5rem" }}>
          {result.notes.map((n) => (
            <li key={n}>{n}</li>
          ))}
        </ul>
      ) : null}
    </section>
  );
}
