// The 3D arm (a viser scene on its own port) in an iframe, told what to show: a live session
// (the wrist follows the tracked tremor, exaggerated by the factor shown) or a TMD
// recommendation (the absorbers where they sit).

import { useEffect, useRef, useState } from "preact/hooks";
import { get, put } from "../api/client";
import type { Viz } from "../api/types";
import { Choice, errorText, useId } from "./ui";

export type ArmTarget = { show: "live"; session_id: number } | { show: "tmd"; recommendation_id: number };

const FACTORS = [1, 2, 5, 10, 20];
/** Viser's desktop layout needs 576 px; a narrower view is drawn at this width and scaled. */
const MIN_FRAME_PX = 600;
const HEIGHT_PX = 340;

const SOFTWARE_RENDERERS = /swiftshader|llvmpipe|softpipe|software/i;

/** Whether this browser draws WebGL on the CPU (no GPU): then a 3D view that redraws 30
 * times a second takes the cores the live charts need. */
export function softwareWebGL(doc: Document = document): boolean {
  try {
    const gl = doc.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return SOFTWARE_RENDERERS.test(renderer);
  } catch {
    return false;
  }
}

/** The iframe's drawn width and CSS scale for a container `width` px wide. */
export function frameScale(width: number): { width: number; scale: number } {
  if (!(width > 0) || width >= MIN_FRAME_PX) return { width: Math.max(width, 0), scale: 1 };
  return { width: MIN_FRAME_PX, scale: width / MIN_FRAME_PX };
}

function ScaledFrame({ url, title }: { url: string; title: string }) {
  const wrap = useRef<HTMLDivElement>(null);
  const [box, setBox] = useState({ width: 0, scale: 1 });
  useEffect(() => {
    const el = wrap.current;
    if (!el) return undefined;
    const measure = () => setBox(frameScale(el.clientWidth));
    measure();
    const observer = new ResizeObserver(measure);
    observer.observe(el);
    return () => observer.disconnect();
  }, []);
  const scaled = box.scale < 1;
  return (
    <div ref={wrap} class="arm-wrap" style={{ height: `${HEIGHT_PX}px` }}>
      {box.width ? (
        <iframe
          class="arm-frame"
          src={url}
          title={title}
          data-testid="arm-frame"
          style={{
            width: `${box.width}px`,
            height: `${HEIGHT_PX / box.scale}px`,
            transform: scaled ? `scale(${box.scale})` : undefined,
            transformOrigin: "0 0",
          }}
        />
      ) : null}
    </div>
  );
}

export function Arm3D({
  target,
  canSteer,
  title,
  pauseOnSoftware = false,
}: {
  target: ArmTarget | null;
  canSteer: boolean;
  title: string;
  /** Start paused when WebGL runs on the CPU (the live page: the charts come first). */
  pauseOnSoftware?: boolean;
}) {
  const [paused, setPaused] = useState(() => pauseOnSoftware && softwareWebGL());
  const [viz, setViz] = useState<Viz | null>(null);
  const [error, setError] = useState<string | null>(null);
  const id = useId("arm");
  const key = target ? JSON.stringify(target) : "";

  useEffect(() => {
    let cancelled = false;
    const load = async () => {
      try {
        let v = await get<Viz>("viz");
        if (v.available && target && canSteer) v = await put<Viz>("viz", target);
        if (!cancelled) {
          setViz(v);
          setError(null);
        }
      } catch (err) {
        if (!cancelled) setError(errorText(err));
      }
    };
    void load();
    // While following a live session, refresh what the scene says (waiting, live, ended).
    const refresh =
      target?.show === "live"
        ? setInterval(() => {
            get<Viz>("viz").then(
              (v) => !cancelled && setViz(v),
              () => undefined,
            );
          }, 2000)
        : undefined;
    return () => {
      cancelled = true;
      clearInterval(refresh);
    };
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [key, canSteer]);

  async function setFactor(factor: number) {
    try {
      setViz(await put<Viz>("viz", { ...(target ?? { show: "idle" }), exaggeration: factor }));
    } catch (err) {
      setError(errorText(err));
    }
  }

  if (paused) {
    return (
      <div class="arm-paused">
        <p class="muted">
          This computer draws 3D on its processor (no graphics card): the 3D arm is paused so that the live charts stay smooth.
        </p>
        <button type="button" onClick={() => setPaused(false)}>
          Show the 3D arm
        </button>
      </div>
    );
  }
  if (error) return <p class="muted">The 3D arm is not available: {error}</p>;
  if (!viz) return <p class="muted">Loading the 3D arm…</p>;
  if (!viz.available || !viz.url) return <p class="muted">The 3D arm is not available: {viz.detail}</p>;
  const showsOther = target && ((target.show === "live" && viz.session_id !== target.session_id) || (target.show === "tmd" && viz.recommendation_id !== target.recommendation_id));
  return (
    <div>
      <ScaledFrame url={viz.url} title={title} />
      <div class="row small" style={{ marginTop: "0.4rem" }}>
        <span class="muted" aria-live="polite">
          {viz.status}
        </span>
        <span style={{ flex: 1 }} />
        {target?.show === "live" ? (
          canSteer ? (
            <>
              <span id={id}>Wrist motion shown ×</span>
              <Choice labelledBy={id} value={viz.exaggeration} options={[...new Set([...FACTORS, viz.exaggeration])].sort((a, b) => a - b)} onChange={(f) => void setFactor(f)} small />
            </>
          ) : (
            <span>Wrist motion shown ×{viz.exaggeration}</span>
          )
        ) : null}
      </div>
      {showsOther ? <p class="muted small">The 3D view is shared: it shows what another page asked for last.</p> : null}
      {pauseOnSoftware ? (
        <button type="button" class="link small" onClick={() => setPaused(true)}>
          Pause the 3D arm
        </button>
      ) : null}
    </div>
  );
}
