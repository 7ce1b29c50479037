// A patient: details, sessions, recordings and reports, and the longitudinal plots (peak
// frequency, tremor power, amplitude per task over time).

import type uPlot from "uplot";
import { get, query } from "../api/client";
import type { ClinicalSession, LongitudinalPoint, Page, Patient, Recording, ReportSummary, User } from "../api/types";
import { axis, Chart, smallValues } from "../charts/Chart";
import { longitudinalSeries, type Metric } from "../charts/longitudinal";
import { CHANNEL_COLOURS } from "../charts/palette";
import { ErrorBox, Legend, Loading, PageHead, TableWrap, useLoad } from "../components/ui";
import { dateTime, duration, hz, num, withUnit } from "../lib/format";
import { href } from "../router";

const TASK_COLOURS: Record<string, string> = {
  rest: CHANNEL_COLOURS[0],
  postural: CHANNEL_COLOURS[1],
  kinetic: CHANNEL_COLOURS[2],
  custom: CHANNEL_COLOURS[3],
  unassigned: CHANNEL_COLOURS[5],
};
const TASK_LABELS: Record<string, string> = { unassigned: "no task (uploads)" };
const DAY_S = 86400;

/** The dates shown: the points' span padded by 5%, at least a fortnight either side. */
export function timeRange(lo: number, hi: number): [number, number] {
  const pad = Math.max(0.05 * (hi - lo), 14 * DAY_S);
  return [lo - pad, hi + pad];
}

/** The x scale of a longitudinal chart: the dates shown come from the points' own dates. Not
 * from the min and max uPlot passes: for a single date (one session, the first visit) uPlot
 * widens its time scale to 1000 days (86400 / its 1e-3 "ms"), which put the points against
 * the left edge of an axis running almost three years ahead. */
export function dateScale(xs: number[]): { time: true; range: () => [number, number] } {
  return { time: true, range: () => (xs.length ? timeRange(xs[0], xs[xs.length - 1]) : timeRange(Date.now() / 1000, Date.now() / 1000)) };
}

/** Values from 0 (or below, for negative values) to 10% above the largest. */
export function valueRange(lo: number, hi: number): [number, number] {
  const top = Math.max(hi, 0);
  return [Math.min(0, lo), top > 0 ? top * 1.15 : 1];
}

function LongitudinalChart({ points, metric, title }: { points: LongitudinalPoint[]; metric: Metric; title: string }) {
  const s = longitudinalSeries(points, metric);
  if (!s.xs.length) return null;
  const unit = s.units.length === 1 ? s.units[0] : "mixed units";
  // the condition is named once more than one is plotted (a treated trial's line is dashed)
  const byCondition = new Set(s.conditions).size > 1;
  const labels = s.tasks.map(
    (t, k) => (TASK_LABELS[t] ?? t) + (byCondition ? `, ${s.conditions[k] || "no condition"}` : "") + (s.units.length > 1 ? ` (${s.seriesUnits[k]})` : ""),
  );
  const treated = (k: number) => s.conditions[k] !== "" && s.conditions[k] !== "baseline";
  const options: Omit<uPlot.Options, "width"> = {
    height: 200,
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: dateScale(s.xs), y: { range: (_u, lo, hi) => valueRange(lo, hi) } },
    // the unit alone on the value axis (the metric is the chart's title): the rotated
    // "Tremor power ((rad/s)²)" did not fit the chart's height and lost its end
    axes: [axis("Session date"), axis(unit, { size: 64, ...smallValues() })],
    series: [
      {},
      ...s.tasks.map((t, k) => ({
        label: labels[k],
        stroke: TASK_COLOURS[t] ?? CHANNEL_COLOURS[6],
        width: 2,
        dash: treated(k) ? [6, 4] : undefined,
        spanGaps: true,
        // a treated trial's points are hollow, so that one session's two points (a line needs
        // two sessions) still tell baseline from FES
        points: { show: true, size: 8, fill: treated(k) ? "#ffffff" : (TASK_COLOURS[t] ?? CHANNEL_COLOURS[6]) },
      })),
    ],
  };
  return (
    <div>
      <h3 class="chart-title">{title}</h3>
      <Chart
        key={`${metric}-${s.xs.length}-${labels.join()}`}
        options={options}
        data={[s.xs, ...s.ys] as uPlot.AlignedData}
        label={`${title} per task over time: ${labels.join(", ")}`}
      />
      <Legend items={s.tasks.map((t, k) => ({ label: labels[k], colour: TASK_COLOURS[t] ?? CHANNEL_COLOURS[6], dashed: treated(k) }))} />
      {byCondition ? <p class="muted small">Treated trials (FES): dashed line, hollow points.</p> : null}
      {s.units.length > 1 ? <p class="muted small">The reports differ in their dominant sensor, so their units differ: one line per unit.</p> : null}
    </div>
  );
}

export function PatientPage({ id, user }: { id: number; user: User }) {
  const patient = useLoad((signal) => get<Patient>(`patients/${id}`, signal), [id]);
  const sessions = useLoad((signal) => get<Page<ClinicalSession>>(`sessions${query({ patient_id: id, limit: 100 })}`, signal), [id]);
  const recordings = useLoad((signal) => get<Page<Recording>>(`recordings${query({ patient_id: id, limit: 100 })}`, signal), [id]);
  const reports = useLoad((signal) => get<Page<ReportSummary>>(`reports${query({ patient_id: id, limit: 200 })}`, signal), [id]);
  const trend = useLoad((signal) => get<{ points: LongitudinalPoint[]; superseded_reports?: number }>(`patients/${id}/longitudinal`, signal), [id]);
  const p = patient.data;
  const writer = user.role !== "viewer";
  const reportsByRecording = new Map<number, ReportSummary[]>();
  for (const r of reports.data?.items ?? []) reportsByRecording.set(r.recording_id, [...(reportsByRecording.get(r.recording_id) ?? []), r]);

  if (patient.error) {
    return (
      <main id="main">
        <ErrorBox error={patient.error} />
      </main>
    );
  }
  if (!p) {
    return (
      <main id="main">
        <Loading what="Loading the patient" />
      </main>
    );
  }
  const points = trend.data?.points ?? [];
  return (
    <main id="main">
      <PageHead title={`Patient ${p.code}`} sub={p.diagnosis || "No diagnosis recorded"}>
        {writer ? (
          <>
            <a class="button primary" href={href({ page: "new-live", patientId: p.id })}>
              New live session
            </a>
            <a class="button" href={href({ page: "upload", patientId: p.id })}>
              Upload a recording
            </a>
          </>
        ) : null}
      </PageHead>
      <div class="grid sidebar">
        <div>
          <section class="card" aria-labelledby="trend-title">
            <h2 id="trend-title">Over time</h2>
            <ErrorBox error={trend.error} />
            {trend.loading && !trend.data ? <Loading what="Loading the reports" /> : null}
            {trend.data && !points.length ? <p class="muted">No reports yet: record a session or upload a recording.</p> : null}
            {points.length ? (
              <div class="stack">
                <LongitudinalChart points={points} metric="peak_frequency_hz" title="Peak frequency" />
                <LongitudinalChart points={points} metric="band_power" title="Band power" />
                <LongitudinalChart points={points} metric="amplitude" title="Amplitude" />
              </div>
            ) : null}
            {trend.data?.superseded_reports ? (
              <p class="muted small" data-testid="trend-superseded">
                {trend.data.superseded_reports === 1 ? "One report is" : `${trend.data.superseded_reports} reports are`} not plotted: made for a trial before its span or
                recording changed, or by an older version of the analysis than a newer report of the same recording and parameters.
              </p>
            ) : null}
          </section>
          <section class="card" aria-labelledby="recordings-title">
            <h2 id="recordings-title">Recordings and reports</h2>
            <ErrorBox error={recordings.error} />
            {recordings.data && !recordings.data.items.length ? <p class="muted">No recordings yet.</p> : null}
            {recordings.data?.items.length ? (
              <TableWrap label="Recordings table">
                <table>
                  <thead>
                    <tr>
                      <th scope="col">Recording</th>
                      <th scope="col">Source</th>
                      <th scope="col" class="num">
                        Duration
                      </th>
                      <th scope="col" class="num">
                        Rate
                      </th>
                      <th scope="col">Reports</th>
                    </tr>
                  </thead>
                  <tbody>
                    {recordings.data.items.map((r) => (
                      <tr key={r.id}>
                        <td>
                          {r.original_name}
                          <div class="muted small">{dateTime(r.created_at)}</div>
                        </td>
                        <td>
                          {r.source} · {r.format.toUpperCase()}
                        </td>
                        <td class="num">{duration(r.duration_s)}</td>
                        <td class="num">{num(r.fs_hz, 4)} Hz</td>
                        <td>
                          {(reportsByRecording.get(r.id) ?? []).map((rep) => (
                            <div key={rep.id}>
                              <a href={href({ page: "report", id: rep.id })}>
                                Report {rep.id}: {hz(rep.peak_frequency_hz)}, {withUnit(rep.amplitude, rep.amplitude_unit)}
                              </a>
                              {rep.superseded ? <span class="muted small"> (made before its trial's span changed)</span> : null}
                              {rep.outdated ? <span class="muted small" data-testid="report-outdated-mark"> (an older analysis)</span> : null}
                            </div>
                          ))}
                          {!(reportsByRecording.get(r.id) ?? []).length ? <span class="muted">none</span> : null}
                        </td>
                      </tr>
                    ))}
                  </tbody>
                </table>
              </TableWrap>
            ) : null}
          </section>
        </div>
        <aside>
          <section class="card" aria-labelledby="details-title">
            <h2 id="details-title">Details</h2>
            <dl class="facts">
              <dt>Code</dt>
              <dd class="mono">{p.code}</dd>
              <dt>Born</dt>
              <dd>{p.year_of_birth ?? "–"}</dd>
              <dt>Sex</dt>
              <dd>{p.sex}</dd>
              <dt>Body mass</dt>
              <dd>{withUnit(p.body_mass_kg, "kg")}</dd>
              <dt>Height</dt>
              <dd>{p.height_m ? `${p.height_m.toFixed(2)} m` : "–"}</dd>
              <dt>Dominant hand</dt>
              <dd>{p.dominant_hand}</dd>
            </dl>
            {p.notes ? <p class="small" style={{ marginTop: "0.75rem" }}>{p.notes}</p> : null}
          </section>
          <section class="card" aria-labelledby="sessions-title">
            <h2 id="sessions-title">Sessions</h2>
            <ErrorBox error={sessions.error} />
            {sessions.data && !sessions.data.items.length ? <p class="muted">No sessions yet.</p> : null}
            <ul class="marker-list">
              {sessions.data?.items.map((s) => (
                <li key={s.id}>
                  <a href={href(s.status === "live" ? { page: "live", id: s.id } : { page: "session", id: s.id })}>{dateTime(s.started_at)}</a>{" "}
                  <span class={`badge ${s.status === "live" ? "rec" : s.status === "interrupted" ? "warn" : "neutral"}`}>{s.status}</span>
                  {s.device ? <div class="muted small">{s.device}</div> : null}
                </li>
              ))}
            </ul>
          </section>
        </aside>
      </div>
    </main>
  );
}
