"""``tremorlab fes``: the FES closed-loop simulation and the ScienceMode2 emulator.

``tremorlab fes simulate [--json]`` runs the closed-loop cases of Bó & Poignet's Table II on the
virtual wrist (see :mod:`tremorlab.fes.closed_loop`); ``tremorlab fes emulator`` serves an
emulated RehaStim 2 on a pseudo-terminal until interrupted.

The tracker in the loop is chosen by ``--tracker``; the default is :data:`DEFAULT_TRACKER`, the
EKF (``tremorlab.tracking.make_tracker("ekf", fs_hz)``); ``bandpower`` is the simple reference of
:mod:`tremorlab.fes.bandpower`.
"""

import argparse
import json
import math
import sys
import time
from typing import Any

from tremorlab.errors import ConfigError

__all__ = ["DEFAULT_TRACKER", "register", "tracker_factory"]

DEFAULT_TRACKER = "ekf"


def register(sub: Any) -> None:
    p = sub.add_parser("fes", help="FES stiffness control: closed-loop simulation, emulator")
    fes_sub = p.add_subparsers(dest="fes_command", metavar="FES_COMMAND", required=True)

    s = fes_sub.add_parser(
        "simulate",
        help="closed-loop FES on the virtual wrist, beside the paper's Table II",
        description="Closed-loop FES simulation: attenuation by the tracker's P and by the "
        "spectral method, and the mean joint angle shift, for high and low tremor amplitude "
        "with the stiffness model and the impedance model at several B_a.",
    )
    s.add_argument("--json", action="store_true", help="print the cases as JSON")
    s.add_argument("--tracker", default=DEFAULT_TRACKER, help="bandpower or ekf")
    s.add_argument(
        "--active-damping",
        type=float,
        nargs="+",
        default=[0.02, 0.05, 0.12],
        metavar="B_A",
        help="B_a values of the impedance model, N·m·s/rad per unit activation",
    )
    s.add_argument("--duration", type=float, default=40.0, help="trial length, s (default 40)")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(handler=run_simulate)

    e = fes_sub.add_parser("emulator", help="serve an emulated RehaStim 2 (ScienceMode2) on a pty")
    e.add_argument("--seconds", type=float, help="stop after this long (default: until Ctrl-C)")
    e.set_defaults(handler=run_emulator)


def tracker_factory(name: str) -> Any:
    """``fs_hz -> Tracker`` for ``name`` ("bandpower", or any name ``make_tracker`` knows)."""
    if name == "bandpower":
        from tremorlab.fes.bandpower import BandPowerTracker

        return BandPowerTracker
    from tremorlab import tracking

    make = getattr(tracking, "make_tracker", None)
    if make is None:
        raise ConfigError(
            f"the tracker {name!r} is not available in this build (tremorlab.tracking has no "
            "make_tracker); use --tracker bandpower"
        )
    return lambda fs_hz: make(name, fs_hz)


def run_simulate(args: argparse.Namespace) -> int:
    from tremorlab.fes.attenuation import active_damping_for_attenuation, full_cocontraction
    from tremorlab.fes.closed_loop import PAPER_TABLE_II, TrialSetup, run_cases

    if not 20.0 <= args.duration <= 600.0:
        raise ConfigError(f"--duration must be between 20 and 600 s, not {args.duration:g}")
    if any(not (math.isfinite(b) and 0 <= b <= 1) for b in args.active_damping):
        raise ConfigError("each --active-damping value must be between 0 and 1 N·m·s/rad")
    factory = tracker_factory(args.tracker)
    setup = TrialSetup(duration_s=args.duration, seed=args.seed)
    rows = run_cases(factory, active_damping=args.active_damping, setup=setup)
    if args.json:
        print(json.dumps({"cases": [r.as_json() for r in rows]}, indent=2))
        return 0
    print(
        f"FES closed loop: tracker {args.tracker}, {args.duration:g} s trials with and without "
        f"stimulation, compared from {setup.window_start_s:g} s; tremor torque at "
        f"{setup.tremor_frequency_hz:g} Hz; Table I, no gravity moment"
    )
    print(
        f"{'case':<5} {'model':<10} {'B_a':>5} {'P att. %':>9} {'spectral %':>11} "
        f"{'shift °':>8} {'mean a':>7}  controller"
    )
    for r in rows:
        print(
            f"{r.name:<5} {r.model:<10} {r.active_damping:>5.3g} {r.attenuation_power_pct:>9.1f} "
            f"{r.attenuation_spectral_pct:>11.1f} {r.mean_angle_shift_deg:>8.2f} "
            f"{r.mean_activation:>7.2f}  {r.controller_action}"
        )
    p = setup.params
    a = full_cocontraction(p)
    print("Paper, Table II (subjects A and B): P method / spectral method")
    for name, (pw, sp) in PAPER_TABLE_II.items():
        need = [
            active_damping_for_attenuation(p, x, setup.tremor_frequency_hz, a) for x in (pw, sp)
        ]
        print(
            f"  {name:<5} {pw:.2f}% / {sp:.2f}%  -> B_a needed at full co-contraction "
            f"(a = {a:.2f}): {need[0]:.3f} / {need[1]:.3f} N·m·s/rad"
        )
    return 0


def run_emulator(args: argparse.Namespace) -> int:
    from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator

    def show(command: Any) -> None:
        chans = ", ".join(
            f"ch{c.channel} {c.current_ma:g} mA {c.pulse_width_us:g} µs" for c in command.channels
        )
        print(f"{time.strftime('%H:%M:%S')} output: {chans or 'off'}", flush=True)

    with ScienceMode2Emulator(on_stimulation=show) as emulator:
        print(f"ScienceMode2 emulator on {emulator.port} (Ctrl-C to stop)", flush=True)
        deadline = math.inf if args.seconds is None else time.monotonic() + args.seconds
        try:
            while time.monotonic() < deadline:
                time.sleep(min(0.2, max(deadline - time.monotonic(), 0.0)))
        except KeyboardInterrupt:
            print("stopped", file=sys.stderr)
    return 0
