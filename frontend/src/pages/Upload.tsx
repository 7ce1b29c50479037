// Upload a recording (CSV, EDF+/BDF, TSDF as a .zip): drag and drop or choose, a progress bar
// fed by the upload's own events, the server's validation sentence on a bad file; then the
// report is computed and opened.

import { useRef, useState } from "preact/hooks";
import { get, post, query, upload, type UploadProgress } from "../api/client";
import type { Page, Patient, Recording, Report, User } from "../api/types";
import { Alert, errorText, PageHead, useLoad } from "../components/ui";
import { bytes, duration, num } from "../lib/format";
import { href, navigate } from "../router";

const ACCEPT = ".csv,.txt,.edf,.bdf,.zip,.tlrec";
const KNOWN = /\.(csv|txt|edf|bdf|zip|tlrec)$/i;

type Phase =
  | { step: "idle" }
  | { step: "uploading"; progress: UploadProgress }
  | { step: "reporting"; recording: Recording }
  | { step: "failed"; message: string; recording?: Recording };

export function Upload({ patientId, user }: { patientId: number | null; user: User }) {
  const patients = useLoad((signal) => get<Page<Patient>>(`patients${query({ limit: 500 })}`, signal), []);
  const [patient, setPatient] = useState<string>(patientId ? String(patientId) : "");
  const [fsHz, setFsHz] = useState("");
  const [file, setFile] = useState<File | null>(null);
  const [over, setOver] = useState(false);
  const [phase, setPhase] = useState<Phase>({ step: "idle" });
  const abort = useRef<(() => void) | null>(null);
  const input = useRef<HTMLInputElement>(null);
  const busy = phase.step === "uploading" || phase.step === "reporting";

  if (user.role === "viewer") {
    return (
      <main id="main">
        <PageHead title="Upload a recording" />
        <Alert kind="info">Viewers can read reports but not upload recordings.</Alert>
      </main>
    );
  }

  function choose(files: FileList | null | undefined) {
    const f = files?.[0];
    if (!f) return;
    setFile(f);
    setPhase(KNOWN.test(f.name) ? { step: "idle" } : { step: "failed", message: `“${f.name}” is not a CSV, EDF+, BDF, TSDF (.zip) or TremorLab (.tlrec) file; the server will say if it can read it.` });
  }

  async function send(e: Event) {
    e.preventDefault();
    if (!file) return;
    // A rate that does not read was the API's "fs_hz in the form: input should be a valid
    // number, unable to parse string as a number".
    const fs = fsHz.trim().replace(",", ".");
    if (fs && !(Number(fs) > 0 && Number(fs) <= 1e6))
      return setPhase({ step: "failed", message: "The sampling rate must be a number of hertz (100, not “100 Hz”), or left empty when the file has a time_s column." });
    const form = new FormData();
    form.append("file", file, file.name);
    if (patient) form.append("patient_id", patient);
    if (fs) form.append("fs_hz", fs);
    setPhase({ step: "uploading", progress: { loaded: 0, total: file.size } });
    const job = upload<Recording>("recordings", form, (progress) => setPhase({ step: "uploading", progress }));
    abort.current = job.abort;
    let recording: Recording;
    try {
      recording = await job.promise;
    } catch (err) {
      setPhase({ step: "failed", message: errorText(err) });
      return;
    } finally {
      abort.current = null;
    }
    await report(recording);
  }

  /** The report of a stored recording; after a failure, asked again for the same recording
   * (sending the file again would store a second copy). */
  async function report(recording: Recording) {
    setPhase({ step: "reporting", recording });
    try {
      const made = await post<Report>(`recordings/${recording.id}/reports`, {});
      navigate({ page: "report", id: made.id });
    } catch (err) {
      setPhase({ step: "failed", message: `The recording was stored, but its report could not be made: ${errorText(err)}`, recording });
    }
  }
  const stored = phase.step === "failed" ? phase.recording : undefined;

  const progress = phase.step === "uploading" ? phase.progress : null;
  const pct = progress && progress.total ? Math.round((100 * progress.loaded) / progress.total) : null;
  return (
    <main id="main">
      <PageHead title="Upload a recording" sub="CSV, EDF+ or BDF, a TSDF recording as a .zip of its _meta.json and .bin files, or a TremorLab recording (.tlrec, from tremorlab record)." />
      <form class="card" onSubmit={send} aria-labelledby="upload-title">
        <h2 id="upload-title" class="visually-hidden">
          Recording to upload
        </h2>
        <div
          class={`dropzone${over ? " over" : ""}`}
          onDragOver={(e) => {
            e.preventDefault();
            setOver(true);
          }}
          onDragLeave={() => setOver(false)}
          onDrop={(e) => {
            e.preventDefault();
            setOver(false);
            if (!busy) choose(e.dataTransfer?.files);
          }}
          data-testid="dropzone"
        >
          <p class="big">{file ? file.name : "Drop a recording here"}</p>
          <p class="muted">{file ? bytes(file.size) : "or"}</p>
          <input
            ref={input}
            id="upload-file"
            type="file"
            accept={ACCEPT}
            class="visually-hidden file-input"
            disabled={busy}
            onChange={(e) => choose(e.currentTarget.files)}
          />
          <label for="upload-file" class="button" style={{ display: "inline-flex", marginBottom: 0 }}>
            {file ? "Choose another file" : "Choose a file"}
          </label>
        </div>
        <div class="fields" style={{ marginTop: "1rem" }}>
          <div class="field">
            <label for="upload-patient">Patient</label>
            <select id="upload-patient" value={patient} onChange={(e) => setPatient(e.currentTarget.value)} disabled={busy}>
              <option value="">No patient (assign later)</option>
              {patients.data?.items.map((p) => (
                <option key={p.id} value={String(p.id)}>
                  {p.code}
                </option>
              ))}
            </select>
          </div>
          <div class="field">
            <label for="upload-fs">Sampling rate (Hz)</label>
            <input id="upload-fs" inputMode="decimal" value={fsHz} onInput={(e) => setFsHz(e.currentTarget.value)} disabled={busy} />
            <div class="hint">Only for a CSV without a time_s column.</div>
          </div>
        </div>
        {progress ? (
          <div class="field">
            <label for="upload-progress">Uploading {file?.name}</label>
            <progress id="upload-progress" max={100} value={pct ?? undefined} />
            <div class="hint tabular" aria-live="polite">
              {bytes(progress.loaded)} of {bytes(progress.total)}
              {pct !== null ? ` (${pct}%)` : ""}
            </div>
          </div>
        ) : null}
        {phase.step === "reporting" ? (
          <Alert kind="info" live>
            Stored {phase.recording.original_name}: {duration(phase.recording.duration_s)} at {num(phase.recording.fs_hz, 4)} Hz,{" "}
            {phase.recording.channels.length} channels. Computing the report…
          </Alert>
        ) : null}
        {phase.step === "failed" ? (
          <Alert kind="error">
            {phase.message}
            {phase.recording && phase.recording.patient_id ? (
              <>
                {" "}
                <a href={href({ page: "patient", id: phase.recording.patient_id })}>Open the patient</a>.
              </>
            ) : null}
          </Alert>
        ) : null}
        <div class="row">
          {stored ? (
            <button class="primary" type="button" onClick={() => void report(stored)}>
              Make the report again
            </button>
          ) : (
            <button class="primary" type="submit" disabled={!file || busy}>
              {phase.step === "uploading" ? "Uploading…" : phase.step === "reporting" ? "Computing the report…" : "Upload and report"}
            </button>
          )}
          {phase.step === "uploading" ? (
            <button type="button" onClick={() => abort.current?.()}>
              Cancel
            </button>
          ) : null}
        </div>
      </form>
    </main>
  );
}
