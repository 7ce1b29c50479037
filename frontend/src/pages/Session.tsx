// A stored session: its trials, recordings with their reports, and the stimulation log.

import { useState } from "preact/hooks";
import { get, post, query } from "../api/client";
import type { ClinicalSession, Page, Patient, Recording, ReportSummary, Trial, User } from "../api/types";
import { ErrorBox, Loading, PageHead, useLoad } from "../components/ui";
import { dateTime, duration, hz, num, withUnit } from "../lib/format";
import { href } from "../router";
import { AttenuationTable } from "./Report";

interface StimulationEvent {
  id: number;
  time_s: number;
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

export function SessionPage({ id, user }: { id: number; user: User }) {
  const session = useLoad((signal) => get<ClinicalSession>(`sessions/${id}`, signal), [id]);
  const patientId = session.data?.patient_id;
  const patient = useLoad((signal) => (patientId ? get<Patient>(`patients/${patientId}`, signal) : Promise.resolve(undefined)), [patientId]);
  const trials = useLoad((signal) => get<Page<Trial>>(`trials${query({ session_id: id, limit: 200 })}`, signal), [id]);
  const recordings = useLoad((signal) => get<Page<Recording>>(`recordings${query({ session_id: id, limit: 100 })}`, signal), [id]);
  const reports = useLoad((signal) => get<Page<ReportSummary>>(`reports${query({ session_id: id, limit: 200 })}`, signal), [id]);
  const stim = useLoad((signal) => get<Page<StimulationEvent>>(`sessions/${id}/stimulation-events${query({ limit: 500 })}`, signal), [id]);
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
          <div class="table-wrap">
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
          </div>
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
        {stim.data && !stim.data.items.length ? <p class="muted">No stimulation in this session.</p> : null}
        {stim.data?.items.length ? (
          <div class="table-wrap">
            <table>
              <thead>
                <tr>
                  <th scope="col" class="num">
                    Time (s)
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
                    <td class="num">{e.time_s.toFixed(2)}</td>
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
          </div>
        ) : null}
      </section>
    </main>
  );
}
