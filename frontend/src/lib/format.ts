// Number and unit formatting for a clinician: fixed, legible, with the unit always shown.

/** A number with `digits` significant digits, or an en dash when missing. */
export function num(value: number | null | undefined, digits = 3): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "–";
  if (value === 0) return "0";
  const abs = Math.abs(value);
  if (abs >= 1e5 || abs < 1e-3) return value.toExponential(Math.max(0, digits - 1));
  return Number(value.toPrecision(digits)).toString();
}

/** Hz with two decimals ("6.61 Hz"). */
export function hz(value: number | null | undefined): string {
  return value === null || value === undefined || !Number.isFinite(value) ? "–" : `${value.toFixed(2)} Hz`;
}

/** A ratio as a percentage with one decimal ("2.8%"). */
export function pct(ratio: number | null | undefined): string {
  return ratio === null || ratio === undefined || !Number.isFinite(ratio) ? "–" : `${(100 * ratio).toFixed(1)}%`;
}

/** A half-power band "6.20–7.00 Hz"; an edge the spectrum never reached is said so. */
export function band(edges: [number | null, number | null] | null | undefined): string {
  if (!edges || (edges[0] === null && edges[1] === null)) return "–";
  if (edges[0] === null) return `below ${edges[1]!.toFixed(2)} Hz`;
  if (edges[1] === null) return `above ${edges[0].toFixed(2)} Hz`;
  return `${edges[0].toFixed(2)}–${edges[1].toFixed(2)} Hz`;
}

/** Seconds as m:ss or h:mm:ss. */
export function duration(seconds: number | null | undefined): string {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  const s = Math.max(0, Math.round(seconds));
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const r = String(s % 60).padStart(2, "0");
  return h > 0 ? `${h}:${String(m).padStart(2, "0")}:${r}` : `${m}:${r}`;
}

/** Bytes for people ("3.9 MiB"). */
export function bytes(n: number | null | undefined): string {
  if (n === null || n === undefined || !Number.isFinite(n)) return "–";
  const units = ["bytes", "KiB", "MiB", "GiB"];
  let v = n;
  let i = 0;
  while (v >= 1024 && i < units.length - 1) {
    v /= 1024;
    i += 1;
  }
  return i === 0 ? `${Math.round(v)} bytes` : `${v.toFixed(1)} ${units[i]}`;
}

/** A server sentence for display: capital first letter, final full stop. A sentence that
 * starts with a name (a file's, a channel's: "inf.csv is empty", "gyro_x has ...") keeps it
 * as it is: only a plain word is capitalised. */
export function sentence(text: string | null | undefined): string {
  const t = (text ?? "").trim();
  if (!t) return "";
  const first = t.split(/\s/, 1)[0];
  const plainWord = /^[a-z][a-z'-]*[,:;]?$/.test(first);
  const s = plainWord ? t[0].toUpperCase() + t.slice(1) : t;
  return /[.!?…]$/.test(s) ? s : `${s}.`;
}

/** A date and time in the clinic's locale ("13 Dec 2026, 10:04"). */
export function dateTime(iso: string | null | undefined): string {
  if (!iso) return "–";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return "–";
  return d.toLocaleString(undefined, { day: "numeric", month: "short", year: "numeric", hour: "2-digit", minute: "2-digit" });
}

/** A date in the clinic's locale ("13 Dec 2026"). */
export function date(iso: string | null | undefined): string {
  if (!iso) return "–";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return "–";
  return d.toLocaleDateString(undefined, { day: "numeric", month: "short", year: "numeric" });
}

/** A value with its unit, the unit after a thin space ("2.41 deg", "0.0123 (rad/s)²"). */
export function withUnit(value: number | null | undefined, unit: string | null | undefined, digits = 3): string {
  const v = num(value, digits);
  return v === "–" || !unit ? v : `${v} ${unit}`;
}
