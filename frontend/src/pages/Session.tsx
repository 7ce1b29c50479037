// A stored session: its trials, recordings with their reports, and the stimulation log.

import { useState } from "preact/hooks";
import { get, post, query } from "../api/client";
import type { ClinicalSession, Page, Patient, Recording, ReportSummary, Trial, User } from "../api/types";
import { ErrorBox, Loading, PageHead, TableWrap, useLoad } from "../components/ui";
import { dateTime, duration, hz, num, withUnit } from "../lib/format";
import { href } from "../router";
import { AttenuationTable } from "./Report";

interface StimulationEvent {
  id: number;
  /** from the session's start (its preview included) */
  time_s: number;
  /** its UTC instant */
  at?: string | null;
  channel: string;
  current_ma: number;
  pulse_width_us: number;
  frequency_hz: number;
  kind: string;
  reason: string | null;
}

/** A trial's report made again for its current span (its span or recording changed since). */
function RemakeReport({ trial, recordingId, onMade }: { trial: Trial; recordingId: number; onMade: () => void }) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<unknown>(null);
  const remake = async () => {
    setBusy(true);
    setError(null);
    try {
      await post<ReportSummary>(`recordings/${trial.recording_id ?? recordingId}/reports`, { trial_id: trial.id });
      onMade();
    } catch (e) {
      setError(e);
    } finally {
      setBusy(false);
    }
  };
  return (
    <>
      <button type="button" onClick={remake} disabled={busy}>
        {busy ? "Making the report…" : "Make the report again"}
      </button>
      <ErrorBox error={error} />
    </>
  );
}

const STIM_PAGE = 500; // the API's largest page

/** Where a stimulation change falls in the session's recording (s from its first sample, as
 * the trials count), from its instant and the recording's start; null when either is unknown. */
export function recordingTime(at: string | null | undefined, recordingStart: string | null | undefined): number | null {
  const a = at ? Date.parse(at) : Number.NaN;
  const r = recordingStart ? Date.parse(recordingStart) : Number.NaN;
  return Number.isFinite(a) && Number.isFinite(r) ? (a - r) / 1000 : null;
}

export function SessionPage({ id, user }: { id: number; user: User }) {
  const [stimOffset, setStimOffset] = useState(0);
  const session = useLoad((signal) => get<ClinicalSession>(`sessions/${id}`, signal), [id]);
  const patientId = session.data?.patient_id;
  const patient = useLoad((signal) => (patientId ? get<Patient>(`patients/${patientId}`, signal) : Promise.resolve(undefined)), [patientId]);
  const trials = useLoad((signal) => get<Page<Trial>>(`trials${query({ session_id: id, limit: 200 })}`, signal), [id]);
  const recordings = useLoad((signal) => get<Page<Recording>>(`recordings${query({ session_id: id, limit: 100 })}`, signal), [id]);
  const reports = useLoad((signal) => get<Page<ReportSummary>>(`reports${query({ session_id: id, limit: 200 })}`, signal), [id]);
  const stim = useLoad(
    (signal) => get<Page<StimulationEvent>>(`sessions/${id}/stimulation-events${query({ limit: STIM_PAGE, offset: stimOffset })}`, signal),
    [id, stimOffset],
  );
  if (session.error)
    return (
      <main id="main">
        <ErrorBox error={session.error} />
      </main>
    );
  const s = session.data;
  if (!s)
    return (
      <main id="main">
        <Loading what="Loading the session" />
      </main>
    );
  // The stimulation log on the trials' clock (the recording's) when the session has one
  // recording with a start: its own time_s counts from the session's start, preview included,
  // seconds away from the trials' From and To.
  const recs = recordings.data?.items ?? [];
  const recStart = recs.length === 1 ? recs[0].start_time : null;
  const onRecordingClock = Boolean(recStart) && (stim.data?.items ?? []).every((e) => recordingTime(e.at, recStart) !== null);
  const stimTime = (e: StimulationEvent) => (onRecordingClock ? recordingTime(e.at, recStart)! : e.time_s);
  // A trial's report of its current span, else (its span changed since) the newest one, marked.
  const reportFor = (trialId: number) => {
    const mine = reports.data?.items.filter((r) => r.trial_id === trialId) ?? [];
    return mine.find((r) => !r.superseded) ?? mine[0];
  };
  return (
    <main id="main">
      <PageHead
        title={`Session of ${dateTime(s.started_at)}`}
        sub={
          <>
            {patient.data ? <a href={href({ page: "patient", id: patient.data.id })}>Patient {patient.data.code}</a> : null} · {s.status}
            {s.device ? ` · ${s.device}` : ""}
          </>
        }
      />
      <section class="card" aria-labelledby="trials-title">
        <h2 id="trials-title">Trials</h2>
        <ErrorBox error={trials.error} />
        {trials.data && !trials.data.items.length ? <p class="muted">No trials in this session.</p> : null}
        {trials.data?.items.length ? (
          <TableWrap label="Trials table">
            <table>
              <thead>
                <tr>
                  <th scope="col">Task</th>
                  <th scope="col">Side</th>
                  <th scope="col">Condition</th>
                  <th scope="col" class="num">
                    From (s)
                  </th>
                  <th scope="col" class="num">
                    To (s)
                  </th>
                  <th scope="col">Report</th>
                </tr>
              </thead>
              <tbody>
                {trials.data.items.map((t) => {
                  const r = reportFor(t.id);
                  return (
                    <tr key={t.id}>
                      <td>{t.task_label || t.task}</td>
                      <td>{t.side ?? "–"}</td>
                      <td>{t.condition}</td>
                      <td class="num">{num(t.start_s, 4)}</td>
                      <td class="num">{num(t.end_s, 4)}</td>
                      <td>
                        {r ? (
                          <a href={href({ page: "report", id: r.id })}>
                            {hz(r.peak_frequency_hz)}, {withUnit(r.amplitude, r.amplitude_unit)}
                          </a>
                        ) : (
                          <span class="muted">none</span>
                        )}
                        {r?.outdated ? <div class="muted small">made by an older analysis</div> : null}
                        {r?.superseded ? (
                          <div class="muted small" data-testid="superseded">
                            made before the trial's span changed{" "}
                            {user.role !== "viewer" ? <RemakeReport trial={t} recordingId={r.recording_id} onMade={reports.reload} /> : null}
                          </div>
                        ) : null}
                      </td>
                    </tr>
                  );
                })}
              </tbody>
            </table>
          </TableWrap>
        ) : null}
      </section>
      {s.summary?.attenuation?.length ? (
        <section class="card" aria-labelledby="att-title">
          <h2 id="att-title">FES attenuation</h2>
          <AttenuationTable rows={s.summary.attenuation} />
        </section>
      ) : null}
      {s.summary?.notes?.length ? (
        <section class="card" aria-labelledby="snotes-title">
          <h2 id="snotes-title">Notes</h2>
          <ul>
            {s.summary.notes.map((n) => (
              <li key={n}>{n}</li>
            ))}
          </ul>
        </section>
      ) : null}
      <section class="card" aria-labelledby="recs-title">
        <h2 id="recs-title">Recordings</h2>
        {recordings.data?.items.map((r) => (
          <p key={r.id}>
            {r.original_name} · {duration(r.duration_s)} at {num(r.fs_hz, 4)} Hz ·{" "}
            {(reports.data?.items ?? [])
              .filter((rep) => rep.recording_id === r.id && rep.trial_id === null)
              .map((rep) => (
                <a key={rep.id} href={href({ page: "report", id: rep.id })}>
                  report {rep.id}{" "}
                </a>
              ))}
            <a href={`/api/v1/recordings/${r.id}.csv`}>CSV</a> · <a href={`/api/v1/recordings/${r.id}.edf`}>EDF+</a>
          </p>
        ))}
        {recordings.data && !recordings.data.items.length ? <p class="muted">No recordings.</p> : null}
      </section>
      <section class="card" aria-labelledby="stim-title">
        <h2 id="stim-title">Stimulation log</h2>
        <ErrorBox error={stim.error} />
        {stim.data && !stim.data.total ? <p class="muted">No stimulation in this session.</p> : null}
        {stim.data?.total ? (
          <p class="muted small" data-testid="stim-clock">
            {onRecordingClock
              ? "Times in seconds from the start of the recording, as the trials' From and To (before it: negative)."
              : "Times in seconds from the start of the session."}
          </p>
        ) : null}
        {stim.data?.items.length ? (
          <TableWrap label="Stimulation log table">
            <table>
              <thead>
                <tr>
                  <th scope="col" class="num">
                    {onRecordingClock ? "In the recording (s)" : "Since the session's start (s)"}
                  </th>
                  <th scope="col">Channel</th>
                  <th scope="col" class="num">
                    Current (mA)
                  </th>
                  <th scope="col" class="num">
                    Pulse width (µs)
                  </th>
                  <th scope="col" class="num">
                    Rate (Hz)
                  </th>
                  <th scope="col">Event</th>
                </tr>
              </thead>
              <tbody>
                {stim.data.items.map((e) => (
                  <tr key={e.id}>
                    <td class="num">{stimTime(e).toFixed(2)}</td>
                    <td>{e.channel}</td>
                    <td class="num">{num(e.current_ma, 3)}</td>
                    <td class="num">{num(e.pulse_width_us, 4)}</td>
                    <td class="num">{num(e.frequency_hz, 3)}</td>
                    <td>
                      {e.kind}
                      {e.reason ? `: ${e.reason}` : ""}
                    </td>
                  </tr>
                ))}
              </tbody>
            </table>
          </TableWrap>
        ) : null}
        {stim.data && stim.data.total > STIM_PAGE ? (
          // A long FES session logs thousands of changes: they come a page at a time, and the
          // page says which (only the first 500 were shown, the e-stops at the end never).
          <div class="row" style={{ marginTop: "0.75rem" }}>
            <span class="muted small" aria-live="polite" data-testid="stim-range">
              Changes {stimOffset + 1}–{Math.min(stimOffset + STIM_PAGE, stim.data.total)} of {stim.data.total}
            </span>
            <span style={{ flex: 1 }} />
            <button type="button" disabled={stimOffset === 0} onClick={() => setStimOffset(Math.max(0, stimOffset - STIM_PAGE))}>
              Earlier changes
            </button>
            <button type="button" disabled={stimOffset + STIM_PAGE >= stim.data.total} onClick={() => setStimOffset(stimOffset + STIM_PAGE)}>
              Later changes
            </button>
          </div>
        ) : null}
      </section>
    </main>
  );
}
