// A report: the dominant tremor in large type, the PSD of each sensor with the peak and the
// half-power band marked, the frequency over time, the metrics table with units, the FES
// attenuation where there is one, the notes, and the downloads (PDF, HTML, CSV, EDF+, JSON).

import { useState } from "preact/hooks";
import type uPlot from "uplot";
import { API, get, post } from "../api/client";
import { type Attenuation, attenuationFor, type ChannelResult, type ClinicalSession, type Patient, type Recording, type Report, type ReportResult, type Trial, type User } from "../api/types";
import { axis, Chart, decades, logRange } from "../charts/Chart";
import { spectrumMarks } from "../charts/markers";
import { colour } from "../charts/palette";
import { type SpectrumGroup, spectrumGroups } from "../charts/spectra";
import { DownloadButton } from "../components/Download";
import { Alert, ErrorBox, Figure, Legend, Loading, PageHead, TableWrap, useLoad } from "../components/ui";
import { band, dateTime, duration, hz, num, pct, sentence } from "../lib/format";
import { href, navigate } from "../router";

function SpectrumChart({ group, frequency }: { group: SpectrumGroup; frequency: number[] }) {
  const m = group.marked;
  const tone = colour("series-tremor");
  const options: Omit<uPlot.Options, "width"> = {
    height: 240,
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: { time: false }, y: { distr: 3, range: (_u, lo, hi) => logRange(lo, hi) } },
    axes: [axis("Frequency (Hz)"), axis(`PSD (${group.unit})`, { size: 64, ...decades() })],
    series: [
      {},
      ...group.lines.map((l) => ({ label: l.name, stroke: l.colour, width: l.principal ? 2.5 : 1.25, spanGaps: false })),
    ],
    plugins: m
      ? [
          spectrumMarks({
            peakHz: m.peak_frequency_hz,
            bandHz: m.half_power_band_hz,
            colour: tone,
            bandFill: colour("band"),
            label: `peak ${hz(m.peak_frequency_hz)}`,
          }),
        ]
      : [],
  };
  return (
    <div>
      <h3 class="chart-title">
        {group.title} <span class="unit">power spectral density</span>
      </h3>
      <Chart
        options={options}
        data={[frequency, ...group.lines.map((l) => l.psd)] as uPlot.AlignedData}
        label={`${group.title} power spectral density; ${m ? `peak of ${m.name} at ${hz(m.peak_frequency_hz)}, half-power band ${band(m.half_power_band_hz)}` : "no peak"}`}
      />
      <Legend
        items={[
          ...group.lines.map((l) => ({ label: l.name, colour: l.colour })),
          ...(m ? [{ label: `peak of ${m.name}`, colour: tone, dashed: true }, { label: `half-power band ${band(m.half_power_band_hz)}`, colour: "rgba(11, 87, 164, 0.25)", box: true }] : []),
        ]}
      />
    </div>
  );
}

/** The frequency-over-time chart's y range: at least `minSpanHz` wide around the data, so that
 * windows a few thousandths of a hertz apart (far below the spectra's resolution) do not fill
 * the chart as if the tremor's frequency wandered (5.196-5.199 Hz for a steady 5.2 Hz). */
export function frequencyRange(lo: number | null, hi: number | null, minSpanHz = 1): [number, number] {
  if (lo === null || hi === null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [0, minSpanHz];
  const span = hi - lo;
  if (span < minSpanHz) {
    const mid = (lo + hi) / 2;
    const bottom = Math.max(0, mid - minSpanHz / 2);
    return [bottom, bottom + minSpanHz];
  }
  return [Math.max(0, lo - 0.05 * span), hi + 0.05 * span];
}

function FrequencyOverTime({ fot }: { fot: NonNullable<ReportResult["frequency_over_time"]> }) {
  const f = fot.frequency_hz.map((v) => v ?? null);
  const withTremor = f.map((v, i) => (fot.tremor[i] ? v : null));
  const without = f.map((v, i) => (fot.tremor[i] ? null : v));
  const on = colour("series-frequency");
  const off = colour("series-raw");
  const times = fot.times_s;
  const long = times.length > 1 && times[times.length - 1] - times[0] > 120;
  const options: Omit<uPlot.Options, "width"> = {
    height: 220,
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: { time: false }, y: { range: (_u, lo, hi) => frequencyRange(lo, hi) } },
    axes: [
      long ? axis("Time (m:ss)", { values: (_u, splits) => splits.map((s) => duration(s)) }) : axis("Time (s)"),
      axis("Peak frequency (Hz)", { size: 56 }),
    ],
    series: [
      {},
      { label: "tremor", stroke: on, fill: on, paths: () => null, points: { show: true, size: 6, fill: on, stroke: on } },
      { label: "no tremor", stroke: off, paths: () => null, points: { show: true, size: 5, fill: "#ffffff", stroke: off } },
    ],
  };
  return (
    <div>
      <Chart
        options={options}
        data={[fot.times_s, withTremor, without] as uPlot.AlignedData}
        label={`Peak frequency of each ${num(fot.window_s, 3)} s window over time`}
      />
      <Legend
        items={[
          { label: "window with tremor", colour: on, box: true },
          { label: "window without tremor", colour: off, box: true },
        ]}
      />
    </div>
  );
}

function MetricsTable({ rows }: { rows: ChannelResult[] }) {
  return (
    <TableWrap label="Metrics per channel table">
      <table>
        <caption class="visually-hidden">Metrics per channel</caption>
        <thead>
          <tr>
            <th scope="col">Channel</th>
            <th scope="col" class="num">
              Peak (Hz)
            </th>
            <th scope="col" class="num">
              Half-power band (Hz)
            </th>
            <th scope="col" class="num">
              Damping ratio
            </th>
            <th scope="col" class="num">
              Band power
            </th>
            <th scope="col" class="num">
              Amplitude
            </th>
            <th scope="col" class="num">
              SNR (dB)
            </th>
            <th scope="col" class="num">
              Prominence (dB)
            </th>
            <th scope="col">Tremor</th>
          </tr>
        </thead>
        <tbody>
          {rows.map((c) => (
            <tr key={c.name}>
              <th scope="row" class="mono" style={{ color: "var(--text)", fontWeight: 500 }}>
                {c.name}
              </th>
              <td class="num">{num(c.peak_frequency_hz, 3)}</td>
              <td class="num">{band(c.half_power_band_hz).replace(" Hz", "")}</td>
              <td class="num">
                {num(c.damping_ratio, 2)}
                {c.damping_ratio_corrected !== null ? <span class="muted"> (corr. {num(c.damping_ratio_corrected, 2)})</span> : null}
              </td>
              <td class="num">
                {num(c.band_power, 3)} <span class="muted">{c.band_power_unit}</span>
              </td>
              <td class="num">
                {num(c.amplitude, 3)} <span class="muted">{c.amplitude_unit}</span>
              </td>
              <td class="num">{num(c.peak_snr_db, 3)}</td>
              <td class="num">{num(c.peak_prominence_db, 2)}</td>
              <td>{c.tremor_detected ? <span class="badge ok">yes</span> : <span class="badge neutral">no</span>}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </TableWrap>
  );
}

/** A trial's span as its report covers it: past the recording's end, what was asked and what
 * is covered (the line had said "5–50 s of the recording" of a 20 s recording). */
export function trialSpanText(trial: Pick<Trial, "start_s" | "end_s">, durationS?: number): string {
  const start = num(trial.start_s ?? 0, 4);
  if (trial.end_s === null || trial.end_s === undefined) return `${start}–the end of the recording`;
  if (durationS !== undefined && trial.end_s > durationS) {
    return `${start}–${num(trial.end_s, 4)} s asked, ${start}–${num(durationS, 4)} s covered (the recording ends there)`;
  }
  return `${start}–${num(trial.end_s, 4)} s of the recording`;
}

/** The request that makes `report` again with its parameters: a trial's for its trial (whose
 * span the server puts in: a trial and a span together are refused), else its own span. */
export function remakeBody(report: Pick<Report, "params" | "trial_id">): Record<string, unknown> {
  if (!report.trial_id) return { ...report.params };
  const { start_s: _start, end_s: _end, ...rest } = report.params;
  return { ...rest, trial_id: report.trial_id };
}

/** A report made by an older version of the analysis: said, and (for a writer) made again with
 * the same parameters (a trial's: for its trial, whose span the server puts in). */
function OutdatedNote({ report, user }: { report: Report; user: User }) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<unknown>(null);
  async function again() {
    setBusy(true);
    setError(null);
    try {
      const made = await post<Report>(`recordings/${report.recording_id}/reports`, remakeBody(report));
      navigate({ page: "report", id: made.id });
    } catch (err) {
      setError(err);
    } finally {
      setBusy(false);
    }
  }
  return (
    <Alert kind="warn">
      <span data-testid="report-outdated">
        Made by an older version of TremorLab's analysis (version {report.analysis_version ?? 1}): its figures may differ from the same report made today, and it is not
        plotted in the patient's trend beside a newer one.
      </span>{" "}
      {user.role !== "viewer" ? (
        <button type="button" onClick={() => void again()} disabled={busy}>
          {busy ? "Making it again…" : "Make it again"}
        </button>
      ) : null}
      <ErrorBox error={error} />
    </Alert>
  );
}

export function ReportPage({ id, user }: { id: number; user: User }) {
  const [downloadError, setDownloadError] = useState<string | null>(null);
  const report = useLoad((signal) => get<Report>(`reports/${id}`, signal), [id]);
  const recId = report.data?.recording_id;
  const recording = useLoad((signal) => (recId ? get<Recording>(`recordings/${recId}`, signal) : Promise.resolve(undefined)), [recId]);
  const pid = recording.data?.patient_id;
  const patient = useLoad((signal) => (pid ? get<Patient>(`patients/${pid}`, signal) : Promise.resolve(undefined)), [pid]);
  // A live session's trial report: the session's FES attenuation rows that involve this trial.
  const trialId = report.data?.trial_id;
  const ofTrial = useLoad(
    async (signal) => {
      if (!trialId) return undefined;
      const trial = await get<Trial>(`trials/${trialId}`, signal);
      return { trial, session: await get<ClinicalSession>(`sessions/${trial.session_id}`, signal) };
    },
    [trialId],
  );
  const session = { data: ofTrial.data?.session };
  const trial = ofTrial.data?.trial;
  if (report.error)
    return (
      <main id="main">
        <ErrorBox error={report.error} />
      </main>
    );
  const r = report.data;
  if (!r)
    return (
      <main id="main">
        <Loading what="Loading the report" />
      </main>
    );
  const res = r.result;
  const d = res.dominant;
  const groups = spectrumGroups(res);
  const attenuation = attenuationFor(session.data?.summary, r.id);
  // A live trial's report says which trial it is, and leads back to its session (its duration
  // above is the trial's, not the recording's).
  const trialIndex = session.data?.summary?.reports?.find((x) => x.report_id === r.id)?.trial_index;
  const rec = recording.data;
  return (
    <main id="main">
      <PageHead
        title={`Tremor report ${r.id}`}
        sub={
          <>
            {res.recording.source.name} · {duration(res.recording.duration_s)} at {num(res.recording.fs_hz, 4)} Hz
            {patient.data ? (
              <>
                {" · "}
                <a href={href({ page: "patient", id: patient.data.id })}>Patient {patient.data.code}</a>
              </>
            ) : null}
            {res.recording.start_time ? ` · recorded ${dateTime(res.recording.start_time)}` : ""}
          </>
        }
      >
        {user.role !== "viewer" && d.peak_frequency_hz !== null ? (
          <a class="button primary" href={href({ page: "tmd", reportId: r.id })}>
            TMD recommendation
          </a>
        ) : null}
      </PageHead>
      {trial && session.data ? (
        <p class="muted" data-testid="report-trial" style={{ marginTop: "-0.5rem" }}>
          {trialIndex !== undefined ? `Trial ${trialIndex}` : "A trial"}:{" "}
          {[
            trial.task_label || trial.task,
            trial.side,
            trial.condition,
            r.superseded ? null : trialSpanText(trial, recording.data?.duration_s),
          ]
            .filter(Boolean)
            .join(", ")}{" "}
          ·{" "}
          <a href={href({ page: "session", id: session.data.id })}>the session of {dateTime(session.data.started_at)}</a>
        </p>
      ) : null}
      {r.superseded ? (
        <Alert kind="warn">
          <span data-testid="report-superseded">
            Made for its trial before the trial's span or recording changed: it describes {num(Number(r.params.start_s ?? 0), 4)}–
            {r.params.end_s === null || r.params.end_s === undefined ? "the end" : `${num(Number(r.params.end_s), 4)} s`} of this recording, no longer the trial.
          </span>
        </Alert>
      ) : null}
      {r.outdated ? <OutdatedNote report={r} user={user} /> : null}
      <section class="card" aria-labelledby="dominant-title">
        <h2 id="dominant-title">
          Dominant tremor <span class="muted small">({d.channel ?? "no channel"})</span>{" "}
          {d.tremor_detected ? <span class="badge ok">tremor detected</span> : <span class="badge warn">no tremor detected</span>}
        </h2>
        <div class="figures">
          <Figure label="Peak frequency" value={num(d.peak_frequency_hz, 3)} unit="Hz" testId="report-peak" />
          <Figure label="Amplitude" value={num(d.amplitude, 3)} unit={d.amplitude_unit ?? ""} />
          <Figure label="Band power" value={num(d.band_power, 3)} unit={d.band_power_unit ?? ""} note={`${res.analysis.tremor_band_hz[0]}–${res.analysis.tremor_band_hz[1]} Hz band`} />
          <Figure label="Half-power band" value={band(d.half_power_band_hz).replace(" Hz", "").replace("below ", "< ").replace("above ", "> ")} unit="Hz" note={d.half_power_band_hz && (d.half_power_band_hz[0] === null || d.half_power_band_hz[1] === null) ? "an edge is outside the analysis band" : undefined} />
          <Figure label="Time with tremor" value={res.tremor_time_fraction === null ? "–" : pct(res.tremor_time_fraction).replace("%", "")} unit="%" note={`of ${res.frequency_over_time?.times_s.length ?? 0} window${res.frequency_over_time?.times_s.length === 1 ? "" : "s"}`} />
        </div>
        {!d.tremor_detected && (res.tremor_time_fraction ?? 0) > 0 ? (
          <p class="small muted" data-testid="intermittent-note" style={{ margin: "0.5rem 0 0" }}>
            The spectrum of the whole span shows no clear tremor peak, while {pct(res.tremor_time_fraction)} of its windows hold one: an
            intermittent tremor, or one whose frequency moves (see the frequency over time below).
          </p>
        ) : null}
      </section>
      <div class="grid two">
        {groups.map((g) => (
          <section class="card" key={g.kind} aria-label={`${g.title} spectrum`}>
            <SpectrumChart group={g} frequency={res.spectra!.frequency_hz} />
          </section>
        ))}
      </div>
      {!groups.length ? <p class="muted">This report was made without its spectra (compact), so there is nothing to plot.</p> : null}
      {res.frequency_over_time && res.frequency_over_time.times_s.length ? (
        <section class="card" aria-labelledby="fot-title">
          <h2 id="fot-title">Frequency over time</h2>
          <FrequencyOverTime fot={res.frequency_over_time} />
        </section>
      ) : null}
      <section class="card" aria-labelledby="metrics-title">
        <h2 id="metrics-title">Metrics</h2>
        <MetricsTable rows={[...res.principal_axes, ...res.channels]} />
        <p class="muted small" style={{ marginTop: "0.5rem" }}>
          Band power: the PSD integrated over the tremor band ({res.analysis.tremor_band_hz[0]}–{res.analysis.tremor_band_hz[1]} Hz), SI units. Amplitude:
          of the sine at the peak frequency with the peak's own power (its main lobe's, not the band's: harmonics and noise are not displacement at the peak), as displacement (cm) for
          acceleration and angle (deg) for angular rate. Welch {res.analysis.window},{" "}
          {res.analysis.nperseg} points ({num(res.analysis.window_s, 3)} s), resolution {num(res.analysis.frequency_resolution_hz, 3)} Hz, analysed at{" "}
          {num(res.analysis.fs_hz, 3)} Hz after a {res.analysis.highpass_hz} Hz high-pass.
        </p>
      </section>
      {res.coherence?.length ? (
        // how closely each EMG drives the motion (the HTML and PDF had it; the page did not)
        <section class="card" aria-labelledby="coherence-title">
          <h2 id="coherence-title">Coherence with EMG</h2>
          <TableWrap label="Coherence of each EMG channel with the motion table">
            <table data-testid="report-coherence">
              <caption class="visually-hidden">Magnitude-squared coherence of each EMG channel with each motion channel at the dominant tremor's frequency</caption>
              <thead>
                <tr>
                  <th scope="col">EMG</th>
                  <th scope="col">Motion</th>
                  <th scope="col" class="num">
                    At (Hz)
                  </th>
                  <th scope="col" class="num">
                    Coherence (0–1)
                  </th>
                </tr>
              </thead>
              <tbody>
                {res.coherence.map((c) => (
                  <tr key={`${c.emg}-${c.acc}`}>
                    <td>{c.emg}</td>
                    <td>{c.acc}</td>
                    <td class="num">{num(c.frequency_hz, 3)}</td>
                    <td class="num">{num(c.value, 2)}</td>
                  </tr>
                ))}
              </tbody>
            </table>
          </TableWrap>
          <p class="muted small">Magnitude-squared coherence at the dominant tremor's frequency: 1 when the EMG's envelope and the motion move together there, 0 when they are unrelated.</p>
        </section>
      ) : null}
      {attenuation.length ? (
        <section class="card" aria-labelledby="fes-title">
          <h2 id="fes-title">FES attenuation</h2>
          <AttenuationTable rows={attenuation} />
          <p class="muted small" style={{ marginTop: "0.5rem" }}>
            Each FES trial against the baseline trial of the same task (Bó &amp; Poignet, Table II): the tracker's tremor power ratio, and the spectral
            method.{" "}
            {session.data ? <a href={href({ page: "session", id: session.data.id })}>The session</a> : null}
          </p>
        </section>
      ) : null}
      {res.notes.length ? (
        <section class="card" aria-labelledby="notes-title">
          <h2 id="notes-title">Notes</h2>
          <ul>
            {res.notes.map((n) => (
              <li key={n}>{n}</li>
            ))}
          </ul>
        </section>
      ) : null}
      <section class="card" aria-labelledby="downloads-title">
        <h2 id="downloads-title">Downloads</h2>
        <div class="row">
          <DownloadButton url={`${API}/reports/${r.id}.pdf`} fallback={`tremor-report-${r.id}.pdf`} onError={setDownloadError}>
            Report (PDF)
          </DownloadButton>
          <a class="button" href={`${API}/reports/${r.id}.html`} target="_blank" rel="noopener">
            Report (HTML)
          </a>
          <DownloadButton url={`${API}/reports/${r.id}`} fallback={`tremor-report-${r.id}.json`} onError={setDownloadError}>
            Report (JSON)
          </DownloadButton>
          <DownloadButton url={`${API}/recordings/${r.recording_id}.csv`} fallback={`recording-${r.recording_id}.csv`} onError={setDownloadError}>
            Recording (CSV)
          </DownloadButton>
          <DownloadButton url={`${API}/recordings/${r.recording_id}.edf`} fallback={`recording-${r.recording_id}.edf`} onError={setDownloadError}>
            Recording (EDF+)
          </DownloadButton>
          {rec ? (
            <DownloadButton url={`${API}/recordings/${r.recording_id}/file`} fallback={rec.original_name} onError={setDownloadError}>
              Original file ({rec.original_name})
            </DownloadButton>
          ) : null}
        </div>
        {downloadError ? (
          <div data-testid="download-error" style={{ marginTop: "0.75rem" }}>
            <Alert kind="error">{sentence(downloadError)}</Alert>
          </div>
        ) : null}
      </section>
    </main>
  );
}

export function AttenuationTable({ rows }: { rows: Attenuation[] }) {
  return (
    <TableWrap label="Attenuation per trial table">
      <table>
        <thead>
          <tr>
            <th scope="col">Task</th>
            <th scope="col" class="num">
              FES trial
            </th>
            <th scope="col" class="num">
              Baseline trial
            </th>
            <th scope="col" class="num">
              Attenuation, tracker power (%)
            </th>
            <th scope="col" class="num">
              Attenuation, spectral (%)
            </th>
            <th scope="col">Notes</th>
          </tr>
        </thead>
        <tbody>
          {rows.map((a) => (
            <tr key={`${a.trial_index}-${a.baseline_trial_index}`}>
              <td>{a.task}</td>
              <td class="num">{a.trial_index}</td>
              <td class="num">{a.baseline_trial_index}</td>
              <td class="num">{num(a.power_pct, 3)}</td>
              <td class="num">{num(a.spectral_pct, 3)}</td>
              <td>{a.notes?.length ? sentence(a.notes.join("; ")) : ""}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </TableWrap>
  );
}
