// Passive tuned-mass dampers from a report: parameters pre-filled from the report and the
// patient, the recommendation table, the response before and after, the 3D arm with the TMDs.

import { useEffect, useState } from "preact/hooks";
import type uPlot from "uplot";
import { get, post } from "../api/client";
import type { Page, Patient, Recording, Report, TmdRecommendation, TmdRequest, User } from "../api/types";
import { axis, Chart, decades, logRange } from "../charts/Chart";
import { spectrumMarks } from "../charts/markers";
import { colour } from "../charts/palette";
import { Arm3D } from "../components/Arm3D";
import { Alert, ErrorBox, Figure, Legend, Loading, PageHead, TableWrap, useAction, useLoad } from "../components/ui";
import { band, dateTime, hz, num } from "../lib/format";
import { href } from "../router";

interface Form {
  body_mass_kg: string;
  height_m: string;
  n: string;
  mass_ratio_pct: string;
  segment: "palm" | "forearm";
  position_pct: string;
}

/** The API's ranges, the model's own (tremorlab.biomech: anthropometry's BODY_MASS_RANGE_KG and
 * HEIGHT_RANGE_M, recommend's MAX_TMDS and MAX_MASS_RATIO; tests/api/test_tmd_api.py checks the
 * API accepts these edges). */
export const TMD_LIMITS = { massKg: [20, 300], heightM: [1.0, 2.5], maxN: 10, maxMassRatio: 0.2 } as const;

/** The request of a form (percentages to fractions); a sentence for the first bad field. */
export function tmdRequest(f: Form): TmdRequest | string {
  const n = Number(f.n);
  const mass = f.body_mass_kg.trim() ? Number(f.body_mass_kg) : undefined;
  const height = f.height_m.trim() ? Number(f.height_m) : undefined;
  const ratio = Number(f.mass_ratio_pct) / 100;
  const position = Number(f.position_pct) / 100;
  const { massKg, heightM, maxN, maxMassRatio } = TMD_LIMITS;
  if (mass !== undefined && !(mass >= massKg[0] && mass <= massKg[1])) return `Body mass must be between ${massKg[0]} and ${massKg[1]} kg.`;
  if (height !== undefined && !(height >= heightM[0] && height <= heightM[1])) return `Height must be between ${heightM[0].toFixed(1)} and ${heightM[1].toFixed(1)} m.`;
  if (!(Number.isInteger(n) && n >= 1 && n <= maxN)) return `The number of TMDs must be a whole number from 1 to ${maxN}.`;
  if (!(ratio > 0 && ratio <= maxMassRatio)) return `The mass ratio must be more than 0% and at most ${100 * maxMassRatio}% of the arm.`;
  if (!(position > 0 && position <= 1)) return "The position must be more than 0% and at most 100% of the segment's length.";
  return { body_mass_kg: mass, height_m: height, n, mass_ratio: ratio, segment: f.segment, position };
}

function ResponseChart({ rec }: { rec: TmdRecommendation }) {
  const r = rec.result;
  const before = colour("series-raw");
  const after = colour("series-after");
  const options: Omit<uPlot.Options, "width"> = {
    height: 260,
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: { time: false }, y: { distr: 3, range: (_u, lo, hi) => logRange(lo, hi) } },
    axes: [
      axis("Frequency (Hz)"),
      axis("|H| (rad/(N·m))", { size: 64, ...decades() }),
    ],
    series: [
      {},
      { label: "with TMDs", stroke: after, width: 3 },
      { label: "without TMDs", stroke: before, width: 2, dash: [6, 4] },
    ],
    plugins: [spectrumMarks({ peakHz: r.peak_frequency_hz, bandHz: r.band_hz, colour: colour("series-tremor"), bandFill: colour("band"), label: `tremor ${hz(r.peak_frequency_hz)}` })],
  };
  return (
    <div>
      <Chart
        key={rec.id}
        options={options}
        data={[r.response.frequency_hz, r.response.after_rad_per_n_m, r.response.before_rad_per_n_m] as uPlot.AlignedData}
        label={`Wrist response before and after the TMDs; predicted reduction ${num(r.predicted_reduction_pct, 3)}% in the ${band(r.band_hz)} band`}
      />
      <Legend
        items={[
          { label: "without TMDs", colour: before, dashed: true },
          { label: "with TMDs", colour: after },
          { label: `tremor band ${band(r.band_hz)}`, colour: "rgba(11, 87, 164, 0.25)", box: true },
        ]}
      />
    </div>
  );
}

function Recommendation({ rec }: { rec: TmdRecommendation }) {
  const r = rec.result;
  return (
    <>
      <section class="card" aria-labelledby="rec-title">
        <h2 id="rec-title">
          Recommendation {rec.id} <span class="muted small">({dateTime(rec.created_at)})</span>
        </h2>
        <div class="figures" style={{ marginBottom: "1rem" }}>
          <Figure label="Predicted reduction" value={num(r.predicted_reduction_pct, 3)} unit="%" note="of the wrist's peak response in the band" testId="tmd-reduction" />
          <Figure label="Total TMD mass" value={num(r.total_mass_g, 3)} unit="g" note={`${num(100 * r.mass_ratio, 2)}% of the arm`} />
          <Figure label="Tremor band" value={band(r.band_hz).replace(" Hz", "")} unit="Hz" note={`peak ${hz(r.peak_frequency_hz)}`} />
        </div>
        <TableWrap label="Recommended dampers table">
          <table data-testid="tmd-table">
            <caption>
              {r.n} TMD{r.n === 1 ? "" : "s"} on the {r.segment}
            </caption>
            <thead>
              <tr>
                <th scope="col">TMD</th>
                <th scope="col" class="num">
                  Mass (g)
                </th>
                <th scope="col" class="num">
                  Stiffness (N/m)
                </th>
                <th scope="col" class="num">
                  Damping (N·s/m)
                </th>
                <th scope="col" class="num">
                  Tuned to (Hz)
                </th>
                <th scope="col" class="num">
                  Damping ratio (%)
                </th>
                <th scope="col" class="num">
                  From the {r.segment === "palm" ? "wrist" : "elbow"} (mm)
                </th>
              </tr>
            </thead>
            <tbody>
              {r.tmds.map((t, i) => (
                <tr key={i}>
                  <td>{i + 1}</td>
                  <td class="num">{num(t.mass_g, 3)}</td>
                  <td class="num">{num(t.stiffness_n_per_m, 4)}</td>
                  <td class="num">{num(t.damping_ns_per_m, 3)}</td>
                  <td class="num">{num(t.frequency_hz, 3)}</td>
                  <td class="num">{num(100 * t.damping_ratio, 3)}</td>
                  <td class="num">{num(t.position_mm, 3)}</td>
                </tr>
              ))}
            </tbody>
          </table>
        </TableWrap>
        <p style={{ marginTop: "0.75rem" }}>{r.sensitivity.text}</p>
      </section>
      <section class="card" aria-labelledby="response-title">
        <h2 id="response-title">Response before and after</h2>
        <ResponseChart rec={rec} />
        <p class="muted small">|H|: {r.response.output}.</p>
      </section>
      <section class="card" aria-labelledby="arm-title">
        <h2 id="arm-title">The arm with its TMDs</h2>
        <Arm3D target={{ show: "tmd", recommendation_id: rec.id }} canSteer={true} title={`3D arm with ${r.n} TMDs on the ${r.segment}`} />
      </section>
      <section class="card" aria-labelledby="assumptions-title">
        <h2 id="assumptions-title">Assumptions</h2>
        <ul class="small">
          {r.assumptions.map((a) => (
            <li key={a}>{a}</li>
          ))}
        </ul>
      </section>
    </>
  );
}

export function TmdPage({ reportId, user }: { reportId: number; user: User }) {
  const report = useLoad((signal) => get<Report>(`reports/${reportId}`, signal), [reportId]);
  const recId = report.data?.recording_id;
  const recording = useLoad((signal) => (recId ? get<Recording>(`recordings/${recId}`, signal) : Promise.resolve(undefined)), [recId]);
  const pid = recording.data?.patient_id;
  const patient = useLoad((signal) => (pid ? get<Patient>(`patients/${pid}`, signal) : Promise.resolve(undefined)), [pid]);
  const previous = useLoad((signal) => get<Page<TmdRecommendation>>(`reports/${reportId}/tmd-recommendations`, signal), [reportId]);
  const [form, setForm] = useState<Form>({ body_mass_kg: "", height_m: "", n: "3", mass_ratio_pct: "2", segment: "palm", position_pct: "45" });
  const [shown, setShown] = useState<TmdRecommendation | null>(null);
  const [invalid, setInvalid] = useState<string | null>(null);
  const p = patient.data;

  // Pre-fill the build from the patient once it is known.
  useEffect(() => {
    if (p) setForm((f) => ({ ...f, body_mass_kg: f.body_mass_kg || (p.body_mass_kg ? String(p.body_mass_kg) : ""), height_m: f.height_m || (p.height_m ? String(p.height_m) : "") }));
  }, [p?.id]);
  useEffect(() => {
    const items = previous.data?.items ?? [];
    if (!shown && items.length) setShown(items[items.length - 1]);
  }, [previous.data]);

  const make = useAction(async (body: TmdRequest) => {
    const rec = await post<TmdRecommendation>(`reports/${reportId}/tmd-recommendations`, body);
    setShown(rec);
    previous.reload();
    return rec;
  });

  const set = (k: keyof Form) => (e: Event) => setForm({ ...form, [k]: (e.currentTarget as HTMLInputElement).value });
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
  const d = r.result.dominant;
  const writer = user.role !== "viewer";
  return (
    <main id="main">
      <PageHead
        title="TMD recommendation"
        sub={
          <>
            From <a href={href({ page: "report", id: r.id })}>report {r.id}</a>: {d.channel}, peak {hz(d.peak_frequency_hz)}, half-power band {band(d.half_power_band_hz)}
            {p ? (
              <>
                {" · "}
                <a href={href({ page: "patient", id: p.id })}>Patient {p.code}</a>
              </>
            ) : null}
          </>
        }
      />
      {writer ? (
        <form
          class="card"
          aria-labelledby="tmd-form-title"
          onSubmit={(e) => {
            e.preventDefault();
            const body = tmdRequest(form);
            if (typeof body === "string") setInvalid(body);
            else {
              setInvalid(null);
              void make.run(body);
            }
          }}
        >
          <h2 id="tmd-form-title">Parameters</h2>
          {invalid ? <Alert kind="error">{invalid}</Alert> : null}
          <ErrorBox error={make.error} />
          <div class="fields">
            <div class="field">
              <label for="tmd-mass">Body mass (kg)</label>
              <input id="tmd-mass" inputMode="decimal" value={form.body_mass_kg} onInput={set("body_mass_kg")} />
              <div class="hint">{p?.body_mass_kg ? "From the patient record." : "Not on the patient record."}</div>
            </div>
            <div class="field">
              <label for="tmd-height">Height (m)</label>
              <input id="tmd-height" inputMode="decimal" value={form.height_m} onInput={set("height_m")} />
              <div class="hint">{p?.height_m ? "From the patient record." : "Not on the patient record."}</div>
            </div>
            <div class="field">
              <label for="tmd-n">Number of TMDs</label>
              <input id="tmd-n" type="number" min={1} max={TMD_LIMITS.maxN} step={1} value={form.n} onInput={set("n")} />
            </div>
            <div class="field">
              <label for="tmd-ratio">TMD mass (% of the arm)</label>
              <input id="tmd-ratio" inputMode="decimal" value={form.mass_ratio_pct} onInput={set("mass_ratio_pct")} />
            </div>
            <div class="field">
              <label for="tmd-segment">Segment</label>
              <select id="tmd-segment" value={form.segment} onChange={set("segment")}>
                <option value="palm">palm</option>
                <option value="forearm">forearm</option>
              </select>
            </div>
            <div class="field">
              <label for="tmd-position">Position (% of the segment)</label>
              <input id="tmd-position" inputMode="decimal" value={form.position_pct} onInput={set("position_pct")} />
              <div class="hint">From the {form.segment === "palm" ? "wrist" : "elbow"}.</div>
            </div>
          </div>
          <button class="primary" type="submit" disabled={make.busy}>
            {make.busy ? "Optimising…" : "Recommend TMDs"}
          </button>
          {make.busy ? (
            <span class="muted" role="status" style={{ marginLeft: "0.75rem" }}>
              The optimiser takes a few seconds.
            </span>
          ) : null}
        </form>
      ) : null}
      {previous.data && previous.data.items.length > 1 ? (
        <div class="row small" style={{ marginBottom: "1rem" }}>
          <label for="tmd-previous" style={{ margin: 0 }}>
            Earlier recommendations
          </label>
          <select
            id="tmd-previous"
            style={{ width: "auto" }}
            value={shown ? String(shown.id) : ""}
            onChange={(e) => setShown(previous.data!.items.find((x) => String(x.id) === e.currentTarget.value) ?? null)}
          >
            {previous.data.items.map((x) => (
              <option key={x.id} value={String(x.id)}>
                {x.id}: {x.result.n} on the {x.result.segment}, {num(x.result.predicted_reduction_pct, 3)}%
              </option>
            ))}
          </select>
        </div>
      ) : null}
      {shown ? <Recommendation rec={shown} /> : previous.data ? <p class="muted">No recommendation yet for this report.</p> : null}
    </main>
  );
}
