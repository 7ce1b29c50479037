// Small building blocks shared by the pages.

import type { ComponentChildren } from "preact";
import { useCallback, useEffect, useRef, useState } from "preact/hooks";
import { ApiError } from "../api/client";
import { sentence } from "../lib/format";

export function Alert({ kind, children, live }: { kind: "error" | "warn" | "ok" | "info"; children: ComponentChildren; live?: boolean }) {
  return (
    <div class={`alert ${kind}`} role={kind === "error" ? "alert" : live ? "status" : undefined}>
      {children}
    </div>
  );
}

/** A table that may be wider than the screen (a phone): it scrolls sideways, the edge that
 * hides columns is shaded (style.css), and the keyboard can scroll it (while it is wider than
 * its box it is a Tab stop, named for a screen reader). */
export function TableWrap({ label, children }: { label: string; children: ComponentChildren }) {
  const ref = useRef<HTMLDivElement>(null);
  // In the Tab order only while it is wider than its box: a table that fits adds no Tab stop.
  const [wide, setWide] = useState(false);
  useEffect(() => {
    const el = ref.current;
    if (!el) return undefined;
    const measure = () => setWide(el.scrollWidth > el.clientWidth + 1);
    measure();
    if (typeof ResizeObserver === "undefined") return undefined;
    const seen = new ResizeObserver(measure);
    seen.observe(el);
    if (el.firstElementChild) seen.observe(el.firstElementChild);
    return () => seen.disconnect();
  }, []);
  return (
    <div ref={ref} class="table-wrap" tabIndex={wide ? 0 : -1} role="region" aria-label={label}>
      {children}
    </div>
  );
}

export function Loading({ what = "Loading" }: { what?: string }) {
  return (
    <p class="muted" role="status">
      {what}…
    </p>
  );
}

export function errorText(err: unknown): string {
  if (err instanceof ApiError) return sentence(err.message);
  if (err instanceof Error) return sentence(err.message);
  return "Something went wrong.";
}

export function ErrorBox({ error }: { error: unknown }) {
  return error ? <Alert kind="error">{errorText(error)}</Alert> : null;
}

/** A current figure in large type: label, value, unit. A number is never broken across lines
 * (a narrow box showed "0.008" over "3"); a range ("5.93–6.26") may break after its dash. */
export function Figure({ label, value, unit, note, testId }: { label: string; value: string; unit?: string; note?: string; testId?: string }) {
  const parts = value.split("–");
  return (
    <div class="figure" data-testid={testId}>
      <div class="label">{label}</div>
      <div class="value" aria-live="off">
        {parts.map((p, i) => (
          <span key={i} class="number">
            {p}
            {i < parts.length - 1 ? "–" : ""}
          </span>
        ))}
        {unit && value !== "–" ? <span class="unit">{unit}</span> : null}
      </div>
      {note ? <div class="note">{note}</div> : null}
    </div>
  );
}

export interface Loaded<T> {
  data: T | undefined;
  error: unknown;
  loading: boolean;
  reload: () => void;
}

/** Load `fetcher()` when `key` changes; `reload()` loads again. */
export function useLoad<T>(fetcher: (signal: AbortSignal) => Promise<T>, key: unknown[]): Loaded<T> {
  const [data, setData] = useState<T | undefined>(undefined);
  const [error, setError] = useState<unknown>(null);
  const [loading, setLoading] = useState(true);
  const [tick, setTick] = useState(0);
  const fetcherRef = useRef(fetcher);
  fetcherRef.current = fetcher;
  useEffect(() => {
    const ctl = new AbortController();
    setLoading(true);
    fetcherRef
      .current(ctl.signal)
      .then((d) => {
        if (!ctl.signal.aborted) {
          setData(d);
          setError(null);
        }
      })
      .catch((e) => {
        if (!ctl.signal.aborted && (e as Error).name !== "AbortError") setError(e);
      })
      .finally(() => {
        if (!ctl.signal.aborted) setLoading(false);
      });
    return () => ctl.abort();
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [...key, tick]);
  const reload = useCallback(() => setTick((t) => t + 1), []);
  return { data, error, loading, reload };
}

/** Run an action with a busy flag and its error; a second run while one is busy does nothing
 * (so that a button may stay focusable, aria-disabled, while its action runs). */
export function useAction<A extends unknown[], R>(action: (...args: A) => Promise<R>) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<unknown>(null);
  const running = useRef(false);
  const run = useCallback(
    async (...args: A): Promise<R | undefined> => {
      if (running.current) return undefined;
      running.current = true;
      setBusy(true);
      setError(null);
      try {
        return await action(...args);
      } catch (e) {
        setError(e);
        return undefined;
      } finally {
        running.current = false;
        setBusy(false);
      }
    },
    [action],
  );
  return { run, busy, error, setError };
}

/**
 * A choice among a few options, as a row of buttons (a radio group: Tab reaches the chosen
 * one, the arrow keys move the choice). For the live page instead of a `<select>`: an open
 * native list takes the keyboard, and the first Esc only closes it, not e-stops.
 */
export function Choice<T extends string | number>({
  labelledBy,
  value,
  options,
  onChange,
  text = String,
  small,
}: {
  labelledBy: string;
  value: T;
  options: readonly T[];
  onChange: (value: T) => void;
  text?: (option: T) => string;
  small?: boolean;
}) {
  const buttons = useRef<(HTMLButtonElement | null)[]>([]);
  const chosen = options.indexOf(value);
  const onKey = (e: KeyboardEvent, i: number) => {
    const step = { ArrowRight: 1, ArrowDown: 1, ArrowLeft: -1, ArrowUp: -1 }[e.key];
    const to = e.key === "Home" ? 0 : e.key === "End" ? options.length - 1 : undefined;
    if (!step && to === undefined) return;
    e.preventDefault();
    const next = to ?? (i + (step ?? 0) + options.length) % options.length;
    onChange(options[next]);
    buttons.current[next]?.focus();
  };
  return (
    <div role="radiogroup" aria-labelledby={labelledBy} class={small ? "segmented small" : "segmented"}>
      {options.map((o, i) => (
        <button
          key={String(o)}
          type="button"
          role="radio"
          aria-checked={i === chosen}
          tabIndex={i === chosen || (chosen < 0 && i === 0) ? 0 : -1}
          ref={(el) => {
            buttons.current[i] = el;
          }}
          onClick={() => onChange(o)}
          onKeyDown={(e) => onKey(e, i)}
        >
          {text(o)}
        </button>
      ))}
    </div>
  );
}

let ids = 0;
/** A stable id for label/control pairs. */
export function useId(prefix = "f"): string {
  const ref = useRef<string | undefined>(undefined);
  if (!ref.current) ref.current = `${prefix}-${++ids}`;
  return ref.current;
}

export function PageHead({ title, sub, children }: { title: string; sub?: ComponentChildren; children?: ComponentChildren }) {
  return (
    <div class="page-head">
      <div>
        <h1>{title}</h1>
        {sub ? <p class="sub">{sub}</p> : null}
      </div>
      {children ? <div class="row">{children}</div> : null}
    </div>
  );
}

export function Legend({ items }: { items: { label: string; colour: string; box?: boolean; dashed?: boolean }[] }) {
  return (
    <div class="legend" aria-hidden="true">
      {items.map((i) => (
        <span key={i.label}>
          <span
            class={`swatch${i.box ? " box" : ""}`}
            style={{ background: i.dashed ? `repeating-linear-gradient(90deg, ${i.colour} 0 5px, transparent 5px 8px)` : i.colour }}
          />
          {i.label}
        </span>
      ))}
    </div>
  );
}
