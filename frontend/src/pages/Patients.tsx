// Patients: the list, searched by code prefix, and a form for a new one (pseudonymous codes).

import { useEffect, useState } from "preact/hooks";
import { get, post, query } from "../api/client";
import type { Page, Patient, User } from "../api/types";
import { Alert, ErrorBox, Loading, PageHead, TableWrap, useAction, useLoad } from "../components/ui";
import { date, num } from "../lib/format";
import { href, navigate } from "../router";

const PAGE = 50;

export function Patients({ user }: { user: User }) {
  const [q, setQ] = useState("");
  const [debounced, setDebounced] = useState("");
  const [offset, setOffset] = useState(0);
  const [adding, setAdding] = useState(false);
  useEffect(() => {
    const t = setTimeout(() => {
      setDebounced(q.trim());
      setOffset(0);
    }, 200);
    return () => clearTimeout(t);
  }, [q]);
  const list = useLoad((signal) => get<Page<Patient>>(`patients${query({ q: debounced, limit: PAGE, offset })}`, signal), [debounced, offset]);
  const writer = user.role !== "viewer";

  return (
    <main id="main">
      <PageHead title="Patients" sub="Patients are stored under a pseudonymous code, never a name.">
        {writer ? (
          <button type="button" class="primary" onClick={() => setAdding((a) => !a)} aria-expanded={adding}>
            New patient
          </button>
        ) : null}
      </PageHead>
      {adding ? <NewPatient onDone={(p) => navigate({ page: "patient", id: p.id })} onCancel={() => setAdding(false)} /> : null}
      <section class="card" aria-labelledby="patients-list">
        <h2 id="patients-list" class="visually-hidden">
          Patient list
        </h2>
        <div class="field" style={{ maxWidth: "360px" }}>
          <label for="patient-search">Search by code</label>
          <input
            id="patient-search"
            type="search"
            placeholder="e.g. PD-00"
            value={q}
            onInput={(e) => setQ(e.currentTarget.value)}
            autocomplete="off"
            spellcheck={false}
          />
          <div class="hint">Codes that start with what you type.</div>
        </div>
        <ErrorBox error={list.error} />
        {list.loading && !list.data ? <Loading what="Loading patients" /> : null}
        {list.data ? (
          <>
            <TableWrap label="Patients table">
              <table>
                <thead>
                  <tr>
                    <th scope="col">Code</th>
                    <th scope="col" class="num">
                      Born
                    </th>
                    <th scope="col">Sex</th>
                    <th scope="col">Diagnosis</th>
                    <th scope="col" class="num">
                      Body mass (kg)
                    </th>
                    <th scope="col" class="num">
                      Height (m)
                    </th>
                    <th scope="col">Added</th>
                  </tr>
                </thead>
                <tbody>
                  {list.data.items.map((p) => (
                    <tr key={p.id}>
                      <td>
                        <a href={href({ page: "patient", id: p.id })} class="mono">
                          {p.code}
                        </a>
                      </td>
                      <td class="num">{p.year_of_birth ?? "–"}</td>
                      <td>{p.sex}</td>
                      <td>{p.diagnosis || "–"}</td>
                      <td class="num">{num(p.body_mass_kg, 3)}</td>
                      <td class="num">{p.height_m ? p.height_m.toFixed(2) : "–"}</td>
                      <td>{date(p.created_at)}</td>
                    </tr>
                  ))}
                </tbody>
              </table>
            </TableWrap>
            {!list.data.items.length ? (
              <p class="muted">{debounced ? `No patient code starts with “${debounced}”.` : "No patients yet."}</p>
            ) : null}
            <div class="row" style={{ marginTop: "0.75rem" }}>
              <span class="muted small" aria-live="polite">
                {list.data.total
                  ? `${offset + 1}–${Math.min(offset + PAGE, list.data.total)} of ${list.data.total} patient${list.data.total === 1 ? "" : "s"}`
                  : ""}
              </span>
              <span class="spacer" style={{ flex: 1 }} />
              <button type="button" disabled={offset === 0} onClick={() => setOffset(Math.max(0, offset - PAGE))}>
                Previous
              </button>
              <button type="button" disabled={offset + PAGE >= list.data.total} onClick={() => setOffset(offset + PAGE)}>
                Next
              </button>
            </div>
          </>
        ) : null}
      </section>
    </main>
  );
}

export interface PatientForm {
  code: string;
  year_of_birth: string;
  sex: string;
  body_mass_kg: string;
  height_m: string;
  dominant_hand: string;
  diagnosis: string;
}

/** The API's own limits (tremorlab.store.patients, api/schemas/clinical.py). */
const CODE = /^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$/;

/** The new patient's request, or a sentence naming the first field that is not right. A
 * number that does not read ("72 kg") was sent as null, and the patient saved without it. */
export function patientBody(form: PatientForm): Record<string, unknown> | string {
  const code = form.code.trim();
  if (!CODE.test(code)) return "The code takes letters, digits, “_”, “.” and “-” (up to 64, starting with a letter or a digit), never a name.";
  const number = (s: string) => (s.trim() === "" ? null : Number(s.trim().replace(",", ".")));
  const year = number(form.year_of_birth);
  if (year !== null && !(Number.isInteger(year) && year >= 1900 && year <= 2100)) return "The year of birth must be a year from 1900 to 2100, or left empty.";
  const mass = number(form.body_mass_kg);
  if (mass !== null && !(mass >= 1 && mass <= 500)) return "The body mass must be in kilograms, from 1 to 500, or left empty.";
  const height = number(form.height_m);
  if (height !== null && !(height >= 0.3 && height <= 2.8)) return "The height must be in metres (1.75, not 175), from 0.3 to 2.8, or left empty.";
  return {
    code,
    year_of_birth: year,
    sex: form.sex,
    body_mass_kg: mass,
    height_m: height,
    dominant_hand: form.dominant_hand,
    diagnosis: form.diagnosis.trim() || null,
  };
}

function NewPatient({ onDone, onCancel }: { onDone: (p: Patient) => void; onCancel: () => void }) {
  const [form, setForm] = useState<PatientForm>({ code: "", year_of_birth: "", sex: "unknown", body_mass_kg: "", height_m: "", dominant_hand: "unknown", diagnosis: "" });
  const [invalid, setInvalid] = useState<string | null>(null);
  const set = (k: keyof PatientForm) => (e: Event) => setForm({ ...form, [k]: (e.currentTarget as HTMLInputElement).value });
  const create = useAction(async () => {
    const body = patientBody(form);
    if (typeof body === "string") return setInvalid(body);
    setInvalid(null);
    onDone(await post<Patient>("patients", body));
  });
  return (
    <section class="card" aria-labelledby="new-patient-title">
      <h2 id="new-patient-title">New patient</h2>
      <form
        onSubmit={(e) => {
          e.preventDefault();
          void create.run();
        }}
      >
        {invalid ? <Alert kind="error">{invalid}</Alert> : null}
        <ErrorBox error={create.error} />
        <div class="fields">
          <div class="field">
            <label for="np-code">Code (pseudonym)</label>
            <input id="np-code" required maxLength={64} value={form.code} onInput={set("code")} placeholder="PD-0042" autocomplete="off" spellcheck={false} />
            <div class="hint">Letters, digits, “_”, “.” and “-”.</div>
          </div>
          <div class="field">
            <label for="np-year">Year of birth</label>
            <input id="np-year" inputMode="numeric" value={form.year_of_birth} onInput={set("year_of_birth")} />
          </div>
          <div class="field">
            <label for="np-sex">Sex</label>
            <select id="np-sex" value={form.sex} onChange={set("sex")}>
              {["unknown", "female", "male", "other"].map((s) => (
                <option key={s} value={s}>
                  {s}
                </option>
              ))}
            </select>
          </div>
          <div class="field">
            <label for="np-mass">Body mass (kg)</label>
            <input id="np-mass" inputMode="decimal" value={form.body_mass_kg} onInput={set("body_mass_kg")} />
          </div>
          <div class="field">
            <label for="np-height">Height (m)</label>
            <input id="np-height" inputMode="decimal" value={form.height_m} onInput={set("height_m")} placeholder="1.75" />
          </div>
          <div class="field">
            <label for="np-hand">Dominant hand</label>
            <select id="np-hand" value={form.dominant_hand} onChange={set("dominant_hand")}>
              {["unknown", "right", "left", "ambidextrous"].map((s) => (
                <option key={s} value={s}>
                  {s}
                </option>
              ))}
            </select>
          </div>
          <div class="field">
            <label for="np-diagnosis">Diagnosis</label>
            <input id="np-diagnosis" maxLength={200} value={form.diagnosis} onInput={set("diagnosis")} placeholder="Parkinson's disease" />
          </div>
        </div>
        <div class="row">
          <button class="primary" type="submit" disabled={create.busy || !form.code.trim()}>
            {create.busy ? "Saving…" : "Save patient"}
          </button>
          <button type="button" onClick={onCancel}>
            Cancel
          </button>
        </div>
      </form>
    </section>
  );
}
