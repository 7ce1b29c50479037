"""``LiveSession``: source -> tracker -> FES controller -> safety -> stimulator, recorder, hub.

Threads of one session (none touch the event loop):

- the source's reader (``SerialSource``) does the per-sample work as each frame arrives, in
  order: tracking (:class:`~tremorlab.live.pipeline.Pipeline`), the controller and the safety
  layer at ``control_hz`` (the paper's 50 Hz loop: a 30 Hz stimulator gains nothing from faster
  updates), and hands the frame to the recorder's buffer — no queue, no extra wake-up per sample;
- the **ticker** publishes about ``update_hz`` decimated updates to the hub, also while no data
  come (so viewers see a lost source);
- the **recorder** wakes ten times a second, appends the buffered frames to the crash-safe
  ``.tlrec`` file and flushes + fsyncs it at least every ``flush_interval_s``;
- with FES, the safety layer's monitor (``guarded``) stops stimulation when data go stale.

The safety layer owns the stop. Besides its own stale-data monitor, the session stops
stimulation the moment the source reports ``lost`` or ``stale`` (an unplug is noticed at the
failing read, well within 100 ms), on an e-stop, on FES disable, at stop, and if the worker
itself fails. After such a stop, stimulation resumes only by an explicit ``enable_fes``.
"""

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

from tremorlab.devices.frames import Frame
from tremorlab.devices.serial_source import StateChange
from tremorlab.errors import ConfigError, DeviceError, TremorLabError
from tremorlab.fes.controller import PatientConfig, StiffnessController
from tremorlab.fes.safety import (
    InterlockError,
    SafetyConfig,
    SafetyLayer,
    SafetyRecord,
    SafetyState,
    SiteLimits,
)
from tremorlab.fes.stimulators.guard import guarded
from tremorlab.live.hub import Publisher
from tremorlab.live.journal import JournalHeader, StimulationJournal, journal_path
from tremorlab.live.pipeline import (
    HOST_RATE_TOLERANCE,
    MISSING_WINDOW_S,
    RATE_TOLERANCE,
    Pipeline,
    Point,
    TrackerFactory,
)
from tremorlab.live.sources import Sources, SourceSpec, open_sources
from tremorlab.recordings.native import NativeWriter
from tremorlab.scheduling import MAX_PRIORITY, check_priority, probe_realtime

__all__ = ["LiveConfig", "LiveOutcome", "LiveSession", "SessionState", "TrialMark"]

log = logging.getLogger(__name__)

SessionState = Literal["starting", "previewing", "recording", "stopping", "completed", "failed"]


VALID_DATA_FOR_FES_S = 1.0
"""FES is enabled only when a sample with a value came within this (s): wider than the safety
layer's 150 ms, so a loaded machine's late sample is not a refusal."""
MAX_MISSING_FOR_FES = 0.5
"""Stimulation stops, and FES is not enabled, while more than this share of the samples of the
last ``MISSING_WINDOW_S`` (1 s) are missing (:attr:`Pipeline.recent_missing_fraction`). A sensor
or radio link that fails intermittently keeps a valid sample coming within every 150 ms, so
the stale-data stop never acts, while the tracker's power, which the controller stimulates on,
rests on a fraction of the data. A link that loses one frame in five (20 %) stays well below."""


@dataclass(frozen=True, slots=True)
class LiveConfig:
    """What a live session runs.

    Attributes
    ----------
    source : SourceSpec
    recording_path : Path
        Where the ``.tlrec`` file is written once recording starts.
    channel : str, optional
        The channel to track; None: the principal tremor axis.
    fes : PatientConfig, optional
        The patient's stimulation configuration; None: no stimulation.
    update_hz : float, Hz, updates published per second
    control_hz : float, Hz, rate of the controller and safety steps (the paper's loop: 50 Hz)
    max_points : int, most points per update
    flush_interval_s : float, s, the recorder's fsync period (<= 1 s)
    source_stale_s : float, s, silence after which the source counts as stale
    trial_settle_s : float, s, tracker settling skipped at the start of a trial's mean P
    realtime_priority : int, SCHED_FIFO priority of the reader (frame -> tracker -> controller
        -> safety step), 1-97, with the stop paths (safety monitor, e-stop thread) one above;
        0: the normal scheduler (:mod:`tremorlab.scheduling`)
    site_limits : SiteLimits, the site's ceilings on current, charge and frequency: ``fes`` is
        fitted under them (:meth:`SiteLimits.apply`: the controller's ``u_ceiling`` keeps both
        muscles' pulses under the charge ceiling), the safety layer caps every pulse by them
        and refuses to start on a frequency the stimulator would give above the ceiling
    """

    source: SourceSpec
    recording_path: Path
    channel: str | None = None
    fes: PatientConfig | None = None
    update_hz: float = 30.0
    control_hz: float = 50.0
    max_points: int = 50
    flush_interval_s: float = 0.5
    source_stale_s: float = 0.25
    trial_settle_s: float = 2.0
    realtime_priority: int = 0
    site_limits: SiteLimits = field(default_factory=SiteLimits)

    def __post_init__(self) -> None:
        # the patient under the site's ceilings, whoever built this: the controller, the
        # safety layer and the status all read this one (SiteLimitError if it cannot be)
        if self.fes is not None:
            object.__setattr__(self, "fes", self.site_limits.apply(self.fes))

    @property
    def stop_path_priority(self) -> int:
        """The stop paths' priority: one above the reader's (0 when real-time is off)."""
        return self.realtime_priority + 1 if self.realtime_priority else 0


@dataclass(slots=True)
class TrialMark:
    """A trial of the session, times in s of the recording (sample index / rate)."""

    index: int
    task: str
    side: str | None
    condition: str
    start_s: float
    end_s: float | None = None
    power_sum: float = 0.0
    power_n: int = 0
    stimulated_n: int = 0  # of those power_n samples, how many with the stimulator on

    @property
    def mean_tremor_power(self) -> float | None:
        return self.power_sum / self.power_n if self.power_n else None

    @property
    def stimulated_fraction(self) -> float | None:
        """Share of the trial's samples (after its settling time) with stimulation on."""
        return self.stimulated_n / self.power_n if self.power_n else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "task": self.task,
            "side": self.side,
            "condition": self.condition,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "mean_tremor_power": self.mean_tremor_power,
            "stimulated_fraction": self.stimulated_fraction,
            # the counts behind both (a dead session process's trials are rebuilt from these)
            "power_samples": self.power_n,
            "stimulated_samples": self.stimulated_n,
        }

    @classmethod
    def from_dict(cls, t: dict[str, Any], *, open_end_s: float) -> "TrialMark":
        """A trial as :meth:`as_dict` gave it (an open one ends at ``open_end_s``)."""
        end_s, n = t.get("end_s"), int(t.get("power_samples") or 0)
        return cls(
            int(t["index"]),
            str(t["task"]),
            t.get("side"),
            str(t["condition"]),
            float(t["start_s"]),
            float(end_s) if end_s is not None else max(open_end_s, float(t["start_s"])),
            power_sum=float(t.get("mean_tremor_power") or 0.0) * n,
            power_n=n,
            stimulated_n=int(t.get("stimulated_samples") or 0),
        )


@dataclass(frozen=True, slots=True)
class LiveOutcome:
    """What a stopped session leaves behind for the store."""

    recording_path: Path | None
    trials: tuple[TrialMark, ...]
    stimulation: tuple[SafetyRecord, ...]
    stimulation_header: JournalHeader  # the records' clock and the frequency
    status: dict[str, Any]


class _Latency:
    """Frame arrival -> estimate computed, s: a histogram since the last reset, in bins 1 %
    wide on a log scale from 1 µs to 100 s (a percentile is its bin's upper edge, so at most
    1 % high; the maximum is exact).

    Why not a ring of values: the status is pushed ten times a second, and a percentile over
    65,536 values took 1.5 ms of the interpreter each time, on the thread that the next frame
    waits for; summing 1,853 bins takes a few tens of µs. Adding a value is O(1).
    """

    _LO_S = 1e-6
    _RATIO = 1.01
    _BINS = 1 + math.ceil(math.log(1e8) / math.log(1.01))

    def __init__(self) -> None:
        self._inv_log = 1.0 / math.log(self._RATIO)
        self._counts: list[int] = []
        self._max = 0.0
        self.reset()

    def add(self, seconds: float) -> None:
        if not math.isfinite(seconds):
            seconds = 1e3  # a clock gone wrong: counted in the last bin, not an error
        k = 0
        if seconds > self._LO_S:
            k = min(int(math.log(seconds / self._LO_S) * self._inv_log) + 1, self._BINS - 1)
        self._counts[k] += 1
        self._max = max(self._max, seconds)

    def reset(self) -> None:
        self._counts = [0] * self._BINS
        self._max = 0.0

    def _upper_s(self, k: int) -> float:
        return self._LO_S * self._RATIO**k

    def percentiles(self) -> dict[str, float | None]:
        cum = np.cumsum(self._counts)
        n = int(cum[-1])
        if n == 0:
            return {"p50_ms": None, "p99_ms": None, "max_ms": None, "n": 0}
        out: dict[str, float | None] = {}
        for name, q in (("p50_ms", 0.50), ("p99_ms", 0.99)):
            k = min(int(np.searchsorted(cum, math.ceil(q * n))), self._BINS - 1)
            out[name] = min(self._upper_s(k), self._max) * 1000
        out["max_ms"] = self._max * 1000
        out["n"] = n
        return out


class LiveSession:
    """One live session (see the module docstring). Start it, drive it, stop it.

    Parameters
    ----------
    config : LiveConfig
    hub : Hub or another Publisher
        Where updates and events go (the event loop's hub, or the pipe of a session process).
    tracker_factory : callable ``fs_hz -> Tracker``
    session_id : int
        The stored session's id (for messages).
    clock : callable, monotonic seconds
    """

    def __init__(
        self,
        config: LiveConfig,
        hub: Publisher,
        tracker_factory: TrackerFactory,
        *,
        session_id: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0 < config.flush_interval_s <= 1.0:
            raise ConfigError("the recorder must fsync at least every second")
        try:  # the reader's; its stop paths run one above
            check_priority(config.realtime_priority, highest=MAX_PRIORITY - 1)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        self.config = config
        self.hub = hub
        self.session_id = session_id
        self.clock = clock
        self._tracker_factory = tracker_factory
        self.state: SessionState = "starting"
        self.started_at = datetime.now(UTC)
        self.started_monotonic_s = clock()
        self.error = ""
        self._sources: Sources | None = None
        self._pipeline: Pipeline | None = None
        self._lock = threading.RLock()
        self._halt = threading.Event()
        self._worker: threading.Thread | None = None
        self._recorder: threading.Thread | None = None
        self._record_buffer: list[Frame] = []
        self._buffer_lock = threading.Lock()
        self._points_lock = threading.Lock()
        self._next_control_s = -math.inf
        self._writer: NativeWriter | None = None
        self._record_first_counter: int | None = None
        self._record_last_counter: int | None = None
        self._recorded = 0
        self._trials: list[TrialMark] = []
        self._trial: TrialMark | None = None
        self._controller: StiffnessController | None = None
        self._safety: SafetyLayer | None = None
        self._journal: StimulationJournal | None = None
        self._estop_lock = threading.Lock()  # an e-stop announced once
        self._torn_down = False  # stop() has run (a failed session is stopped too)
        self._guard = contextlib.ExitStack()
        self._fes_enabled = False
        self._fes_lock = threading.Lock()
        # "FES enabled" set by an enable and cleared by an e-stop or a halt after its stop, one
        # at a time (held only for that: a stop never waits on it for anything else)
        self._enabled_lock = threading.Lock()
        self._rate_said: str | None = None  # a device rate other than the nominal, announced
        self._range_said = False  # values beyond a wrist IMU's full scale, announced
        # a stop of the layer's own as the session said it: (when it latched, the layer's
        # words, the session's), so the status says what the event said
        self._stop_said: tuple[float, str, str] | None = None
        self._seq = 0
        self._next_publish_s = 0.0
        self._last_host_s = math.nan
        self.latency = _Latency()
        self._source_state = "connecting"
        self._source_down = False
        self._resumed_unsaid = False  # the IMU streams again; said with its first frame
        # the stop paths' priority start() could get (0: normal; the reader's is one below)
        self.stop_path_priority = 0
        off = "normal (real-time priority off)"
        self.scheduling: dict[str, str] = {"reader": off, "stop_paths": off}

    # -- life cycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Open the ports, start the threads; the session is then "previewing".

        Raises
        ------
        DeviceError
            A port cannot be opened or the stimulator does not answer (nothing is left open).
        """
        c = self.config
        # real-time only if the stop paths may run above the reader: probe their priority first
        if c.realtime_priority:
            stops = self.scheduling["stop_paths"] = probe_realtime(c.stop_path_priority)
            if stops.startswith("SCHED_FIFO"):
                self.stop_path_priority = c.stop_path_priority
            else:
                self.scheduling["reader"] = (
                    f"normal (the stop paths could not run above it: {stops})"
                )
        self._sources = open_sources(
            c.source,
            fes=c.fes,
            stale_after_s=c.source_stale_s,
            realtime_priority=c.realtime_priority if self.stop_path_priority else 0,
            stimulator_priority=self.stop_path_priority,
        )
        try:
            imu = self._sources.imu
            if imu is None:
                raise DeviceError("no IMU source was opened")
            self._pipeline = Pipeline(
                imu.parser.channels,
                c.source.rate_hz,
                self._tracker_factory,
                channel=c.channel,
                max_points=c.max_points,
            )
            if c.fes is not None and self._sources.stimulator is not None:
                self._controller = StiffnessController(c.fes)
                # the log on disk as it happens, so that a crash does not take it along
                safety_config = SafetyConfig.for_patient(c.fes, site=c.site_limits)
                self._journal = StimulationJournal(
                    journal_path(c.recording_path),
                    JournalHeader(
                        self.started_monotonic_s,
                        self.started_at,
                        self._sources.stimulator.delivered_frequency_hz(safety_config.frequency_hz),
                    ),
                )
                self._safety = SafetyLayer(
                    self._sources.stimulator,
                    safety_config,
                    clock=self.clock,
                    on_record=self._journal.add,
                )
                # The monitor stops stimulation on stale data even if the worker hangs;
                # SIGTERM is handled by the owner: the server's shutdown path, or the session
                # process's handler (tremorlab.live.process), both of which halt stimulation.
                self._guard.enter_context(
                    guarded(
                        self._safety,
                        monitor_period_s=0.02,
                        handle_sigterm=False,
                        realtime_priority=self.stop_path_priority,
                    )
                )
            imu.on_frame = self._on_frame
            imu.add_listener(self._on_source_state)
            imu.start()
        except BaseException:
            self._guard.close()
            self._sources.close()
            raise
        self._worker = threading.Thread(
            target=self._tick, name=f"live-{self.session_id}-ticker", daemon=True
        )
        self._recorder = threading.Thread(
            target=self._record_loop, name=f"live-{self.session_id}-recorder", daemon=True
        )
        self.state = "previewing"
        self._worker.start()
        self._recorder.start()

    def stop(self) -> LiveOutcome:
        """Stop everything (stimulation first), close the recording; idempotent. A failed
        session (its per-sample work raised) is torn down the same way and stays "failed"."""
        with self._lock:
            if self.state in ("stopping", "completed") or self._torn_down:
                return self._outcome()
            self._torn_down = True
            if self.state != "failed":
                self.state = "stopping"
            if self._safety is not None:
                self._safety.shutdown("the session was stopped", orderly=True)
            self._end_trial_locked(self._record_time_s())
        if self._sources is not None and self._sources.imu is not None:
            self._sources.imu.close()  # no more frames: the reader thread ends
        self._halt.set()
        if self._worker is not None:
            self._worker.join(timeout=5.0)
        if self._recorder is not None:
            self._recorder.join(timeout=10.0)
        self._guard.close()
        if self._journal is not None:
            self._journal.close()  # its last records: the stop's
        if self._sources is not None:
            self._sources.close()
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
        with self._lock:
            if self.state == "stopping":
                self.state = "completed"
        self._event("session_stopped", "The session was stopped; its recording is closed.")
        return self._outcome()

    def _controller_state(self) -> str | None:
        """The controller's own state while it drives the output, else "off" ("stimulating"
        after an e-stop or an unplug read as if it still did); None without FES."""
        if self._controller is None:
            return None
        armed = self._safety is not None and self._safety.state == SafetyState.ARMED
        return self._controller.state if armed else "off"

    def _outcome(self) -> LiveOutcome:
        return LiveOutcome(
            recording_path=self.config.recording_path if self._writer is not None else None,
            trials=tuple(self._trials),
            stimulation=tuple(self._safety.log) if self._safety is not None else (),
            stimulation_header=(
                self._journal.header
                if self._journal is not None
                else JournalHeader(self.started_monotonic_s, self.started_at)
            ),
            status=self.status(),
        )

    # -- commands (any thread) -------------------------------------------------------------------
    def record(self) -> None:
        """Start writing the recording (idempotent)."""
        with self._lock:
            self._require_running()
            if self._writer is not None:
                return
            if self._sources is None or self._sources.imu is None:
                raise DeviceError("the session has no source to record")
            imu = self._sources.imu
            self.config.recording_path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = NativeWriter(
                self.config.recording_path,
                imu.parser.channels,
                self.config.source.rate_hz,
                device={
                    "description": self.config.source.describe(),
                    "protocol": self.config.source.protocol,
                },
                flush_interval_s=self.config.flush_interval_s,
                metadata={"session_id": self.session_id, "channel": self.config.channel},
                start_time=datetime.now(UTC),
            )
            self.state = "recording"
            self.latency.reset()  # the figures that matter: while recording, after start-up
        self._event("recording_started", "Recording started.")

    def start_trial(self, *, task: str, side: str | None, condition: str) -> TrialMark:
        """End the current trial, if any, and start another at the present sample."""
        with self._lock:
            self._require_running()
            if self._writer is None:
                raise ConfigError("start recording before marking a trial")
            now_s = self._record_time_s()  # read once: the next trial starts where this ends
            self._end_trial_locked(now_s)
            mark = TrialMark(len(self._trials) + 1, task, side, condition, now_s)
            self._trials.append(mark)
            self._trial = mark
        self._event("trial_started", f"Trial {mark.index} ({task}, {condition}) started.")
        return mark

    def end_trial(self) -> TrialMark | None:
        """End the current trial at the present sample; returns it (None if there was none)."""
        with self._lock:
            ended = self._trial
            self._end_trial_locked(self._record_time_s())
        if ended is not None:
            self._event("trial_ended", f"Trial {ended.index} ended.")
        return ended

    def _end_trial_locked(self, end_s: float) -> None:
        if self._trial is not None:
            self._trial.end_s = end_s
            self._trial = None

    def enable_fes(self) -> None:
        """Arm the safety layer (explicit, logged); the controller decides the output."""
        with self._lock:
            self._require_running()
            if self._safety is None or self._controller is None:
                raise ConfigError("this session was started without FES")
            # interlocks of the session's state (409 over the API), not a device that failed
            if self._source_state != "streaming":
                raise InterlockError(f"the IMU source is {self._source_state}: FES needs live data")
            if self._pipeline is None or not self._pipeline.ready:
                # before, the layer armed and then stopped 150 ms later for "stale sensor
                # data": no sample reaches it until the tracked axis is chosen
                raise InterlockError(
                    "the tracker is still choosing the sensor's axis (about a second after "
                    "the data start): enable FES once the session says it is tracking"
                )
            if not self._valid_data_within(VALID_DATA_FOR_FES_S):
                # before, the layer armed and stopped 150 ms later for "stale sensor data",
                # as often as it was enabled, while the status said the IMU was streaming
                raise InterlockError(
                    f"the IMU's frames carry no valid value (none for {VALID_DATA_FOR_FES_S:g} "
                    "s: a sensor fault, or values beyond its range): FES needs valid live data"
                )
            missing = self._pipeline.recent_missing_fraction
            if missing > MAX_MISSING_FOR_FES:
                raise InterlockError(
                    f"{self._too_few_valid(missing)}: FES needs at most "
                    f"{100 * MAX_MISSING_FOR_FES:.0f} % of them missing"
                )
            self._controller = StiffnessController(self.config.fes or PatientConfig())
            with self._fes_lock:  # ordered with disable_fes, which does not take self._lock
                self._safety.arm(reason="FES enabled by the clinician")
                with self._enabled_lock:  # ordered with an e-stop's or a halt's last word
                    # an e-stop asked during the arm waits for the stimulator, then stops what
                    # the arm started: nothing was enabled (before, this answered as if it had,
                    # and the status said "enabled" while e-stopped)
                    if self._safety.estop_requested:
                        raise InterlockError(
                            "an e-stop came while FES was being enabled: reset it before "
                            "enabling again"
                        )
                    if self._safety.state != SafetyState.ARMED:
                        raise InterlockError(
                            "stimulation was stopped while FES was being enabled "
                            f"({self._safety.stop_reason})"
                        )
                    self._fes_enabled = True

    def disable_fes(self) -> None:
        """Stop stimulation until the next enable_fes. Any thread; a stop path: it never waits
        for the session's lock (a command holding it, as record() creating its file on a slow
        disk), only for an enable under way (its arm) and the stimulator."""
        with self._fes_lock:
            self._fes_enabled = False
            if self._safety is not None:
                self._safety.stop("FES disabled by the clinician", requested=True)

    def halt_stimulation(self, reason: str, *, orderly: bool = False) -> None:
        """End stimulation for the rest of the session (a terminal stop: FES cannot be enabled
        again); the session goes on streaming and recording. Any thread; never raises.
        ``orderly``: the first step of the session's stop (see :meth:`SafetyLayer.shutdown`)."""
        self._fes_enabled = False
        if self._safety is not None:
            armed = self._safety.state == SafetyState.ARMED
            self._safety.shutdown(reason, orderly=orderly)
            with self._enabled_lock:  # an enable that armed while this waited: off too
                self._fes_enabled = False
            if armed:  # announced when it stopped something (the shutdown halts up to 3 times)
                self._event("stimulation_stopped", f"Stimulation is off for good: {reason}.")

    def estop(self, reason: str = "e-stop pressed") -> None:
        """Emergency stop: straight to zero, latched until :meth:`reset_estop`. Never raises.

        Announced once: the dashboard sends each e-stop by two routes at once (the stop
        listener and the main port), and a second press changes nothing."""
        self._fes_enabled = False
        with self._estop_lock:
            already = self._safety is not None and self._safety.state == SafetyState.ESTOPPED
            if self._safety is not None:
                self._safety.estop(reason)
        with self._enabled_lock:  # an enable that armed while this waited: off too
            self._fes_enabled = False
        if not already:
            self._event("estop", "Emergency stop: stimulation is off until the e-stop is reset.")

    def reset_estop(self) -> None:
        if self._safety is not None:
            self._safety.reset_estop(reason="e-stop reset by the clinician")

    def virtual_unplug(self) -> None:
        """Unplug the virtual patient's IMU (for demonstrating and testing fault handling)."""
        streamer = self._sources.streamer if self._sources is not None else None
        if streamer is None:
            raise ConfigError("only a virtual patient's IMU can be unplugged from here")
        streamer.unplug()

    def virtual_replug(self) -> None:
        """Plug the virtual patient's IMU back in (a new pty behind the same path)."""
        streamer = self._sources.streamer if self._sources is not None else None
        if streamer is None:
            raise ConfigError("only a virtual patient's IMU can be plugged in from here")
        streamer.replug()

    def _require_running(self) -> None:
        if self.state not in ("previewing", "recording"):
            raise ConfigError(f"the session is {self.state}")

    # -- status ----------------------------------------------------------------------------------
    def status(self, *, latency: bool = True) -> dict[str, Any]:
        """The session's status (docs/live.md); ``latency=False`` skips the percentiles (the
        per-update path)."""
        src = self._sources.imu if self._sources is not None else None
        pipe = self._pipeline
        trial = self._trial  # read once: end_trial() may end it on another thread meanwhile
        parser = src.parser_stats if src is not None else None
        counters: dict[str, Any] = {
            "frames_good": parser.frames_good if parser else 0,
            "checksum_failures": parser.checksum_failures if parser else 0,
            "resyncs": parser.resyncs if parser else 0,
            "sequence_gaps": parser.sequence_gaps if parser else 0,
            # the device's counter went backwards or repeated (it restarted: an Arduino does
            # when its port is opened again); the session's time goes on at the next sample
            "device_restarts": parser.counter_resets if parser else 0,
            # values beyond a wrist IMU's full scale (a sensor fault), taken as missing
            "values_out_of_range": parser.out_of_range if parser else 0,
            "queue_dropped": src.stats.queue_dropped if src else 0,
            "samples": pipe.samples if pipe else 0,
            "missing_samples": pipe.missing if pipe else 0,
            # of the samples of the last second (MISSING_WINDOW_S), 0 to 1: FES stops above
            # MAX_MISSING_FOR_FES
            "missing_fraction_recent": round(pipe.recent_missing_fraction, 3) if pipe else 0.0,
            "recorded_frames": self._recorded,
            "updates_published": self.hub.published,
            "viewers": self.hub.viewers,
        }
        fes = None
        if self._safety is not None and self.config.fes is not None:
            p = self.config.fes
            fes = {
                "enabled": self._fes_enabled,
                "state": self._safety.state.value,
                "stop_reason": self._stop_reason_said(self._safety),
                # the last stop was the clinician's disable, not a fault (the page says it
                # without the fault's red banner)
                "stop_requested": self._safety.stop_requested,
                "stop_confirmed": self._safety.stop_confirmed,
                "stopped_at_s": self._safety.stopped_at_s,
                "stimulation_s": self._safety.stimulation_time_s,
                "controller": self._controller_state(),
                "site_limits": self.config.site_limits.as_dict(),
                # the controller's ceiling on the co-contraction, the site's ceilings included
                "u_ceiling": p.u_ceiling,
                # asked for, and what the device's timing gives (a RehaStim 2: 29.85 Hz for 30),
                # as the journal's header holds it
                "frequency_hz": p.frequency_hz,
                "delivered_frequency_hz": (
                    self._journal.header.frequency_hz if self._journal is not None else None
                ),
                "limits": [
                    {
                        "channel": m.channel,
                        "muscle": name,
                        "current_ma": m.current_ma,
                        "pw_min_us": m.pw_min_us,
                        "pw_max_us": m.pw_max_us,
                    }
                    for name, m in (("flexor", p.flexor), ("extensor", p.extensor))
                ],
            }
        spec = self.config.source
        return {
            "session_id": self.session_id,
            "state": self.state,
            "error": self.error,
            "source": {
                "kind": spec.kind,
                "port": src.port_path if src is not None else spec.port,
                "protocol": spec.protocol,
                "rate_hz": spec.rate_hz,
                # what the device's own clock gives (None for its first 5 s)
                "device_rate_hz": pipe.device_rate_hz if pipe else None,
                "host_rate_hz": pipe.host_rate_hz if pipe else None,
                "rate_warning": self.rate_warning(),
                "rate_advice": self.rate_advice(),
                "state": self._source_state,
                "description": spec.describe(),
            },
            "channel": {
                "name": pipe.channel_name if pipe else self.config.channel,
                "unit": pipe.unit if pipe else None,
                "direction": pipe.direction if pipe else None,
            },
            "recording": {
                "path": str(self.config.recording_path) if self._writer else None,
                "samples": self._recorded,
                "duration_s": self._record_time_s(),
            },
            "tracking": bool(pipe and pipe.ready),
            "scheduling": (  # the reader's own word once it runs real-time
                {**self.scheduling, "reader": src.scheduling}
                if src is not None and self.stop_path_priority
                else dict(self.scheduling)
            ),
            "trial": trial.as_dict() if trial else None,
            "trials": [t.as_dict() for t in self._trials],
            "fes": fes,
            "counters": counters,
            "latency": self.latency.percentiles() if latency else None,
            "emulator": self._emulator_status(),
            # as the rest of the API writes UTC instants (pydantic): ...Z, not ...+00:00
            "started_at": self.started_at.isoformat().replace("+00:00", "Z"),
        }

    def _emulator_status(self) -> dict[str, Any] | None:
        """The emulated stimulator's output and its recent stops (host monotonic s), so the
        stop latencies can be measured through it from another process."""
        em = self._sources.emulator if self._sources is not None else None
        if em is None:
            return None
        recent = list(em.events[-64:])
        return {
            "active": bool(recent and recent[-1].output.active),
            "stops_s": [e.host_time_s for e in recent if not e.output.active],
            "kinds": [e.kind for e in recent[-8:]],
        }

    # -- threads ---------------------------------------------------------------------------------
    def _on_source_state(self, change: StateChange) -> None:
        """Runs on the source's reader thread: a lost or silent IMU stops stimulation at once."""
        self._source_state = change.state
        safety = self._safety
        unsafe = change.state in ("lost", "stale", "closed")
        if unsafe and safety is not None and safety.state == SafetyState.ARMED:
            why = f"IMU source {change.state}: {change.reason}"
            safety.stop(why)
            # another stop may have latched first (a device fault the monitor found): that one
            self._fes_stopped(
                f"Stimulation stopped: the IMU is {change.state}."
                if safety.stop_reason == why
                else f"Stimulation stopped: {safety.stop_reason}."
            )
        if change.state in ("lost", "stale") and not self._source_down:
            self._source_down = True
            self._event("source_lost", f"The IMU is {change.state}: {change.reason}.")
        elif change.state == "streaming" and self._source_down:
            self._source_down = False
            # said with the first frame after it (_on_frame): stamped now, the event carried
            # the last sample before the loss, and a 10 s outage looked like none
            self._resumed_unsaid = True

    def _on_frame(self, frame: Frame) -> None:
        """Runs on the source's reader thread for every frame, in order."""
        if self.state in ("failed", "completed"):
            return
        try:
            self._process(frame)
        except Exception as err:  # the per-sample work must never fail with stimulation on
            self._fail(err)
        if self._resumed_unsaid:
            self._resumed_unsaid = False
            self._event("source_resumed", "The IMU is streaming again.")

    def _fail(self, err: Exception) -> None:
        log.exception("live session %s failed", self.session_id)
        self.error = f"internal error: {err}"
        self._fes_enabled = False
        if self._safety is not None:
            self._safety.shutdown(f"the session's worker failed: {err}")
        self.state = "failed"
        self._event("stimulation_stopped", "The session failed; stimulation is off.")

    def _fes_stopped(self, message: str) -> None:
        """FES is no longer enabled because the safety layer stopped: say so once.

        Not when the layer is armed again: an enable came in after the stop was seen (the stop
        it answers is over, and clearing the flag would starve the new arm of updates).
        """
        with self._fes_lock:  # held by enable_fes across its arm
            safety = self._safety
            if not self._fes_enabled or (safety is not None and safety.state == SafetyState.ARMED):
                return
            self._fes_enabled = False
        self._event("stimulation_stopped", message)

    def rate_warning(self) -> str | None:
        """One sentence when the device's own clock gives another rate than the session's (more
        than ``RATE_TOLERANCE`` off): its frequencies, times and recording are all off by their
        ratio. None while the rate is not yet measured, and when it agrees, unless it was said
        before: then the session's recording holds that stretch, and the warning stands (a
        device that restarted just before the stop has no rate measured yet; its stored
        session had lost the note)."""
        pipe = self._pipeline
        latched = self._rate_said
        if pipe is not None and pipe.clock_stands_still:
            return (
                "The IMU's own clock stands still while its sample counter runs (a firmware "
                f"fault): its rate cannot be checked against the {pipe.fs_hz:g} Hz this "
                "session was started with."
            )
        rate = pipe.device_rate_hz if pipe is not None else None
        if pipe is None or rate is None or abs(rate / pipe.fs_hz - 1) <= RATE_TOLERANCE:
            arrival = pipe.host_rate_hz if pipe is not None else None
            if (
                pipe is None
                or arrival is None
                or abs(arrival / pipe.fs_hz - 1) <= (HOST_RATE_TOLERANCE)
            ):
                return latched
            return (
                f"The IMU sends {arrival:.4g} samples a second by this computer's clock, not "
                f"the {pipe.fs_hz:g} Hz this session was started with (its own clock says "
                f"otherwise): its frequencies and times are off by a factor of "
                f"{pipe.fs_hz / arrival:.3g}."
            )
        if rate <= 0:  # its clock ran on, its counter stood still: no ratio to give
            return (
                f"The IMU's sample counter stands still while its own clock runs: it sends no "
                f"new sample, not the {pipe.fs_hz:g} Hz this session was started with."
            )
        return (
            f"The IMU's own clock gives {rate:.4g} Hz, not the {pipe.fs_hz:g} Hz this session was "
            f"started with: its frequencies and times are off by a factor of "
            f"{pipe.fs_hz / rate:.3g}."
        )

    def _watch_rate(self) -> None:
        """Say once, as an event, what :meth:`rate_warning` says (the status says it throughout)."""
        if self._rate_said is not None:
            return
        warning = self.rate_warning()
        if warning is None:
            return
        self._rate_said = warning
        self._event("rate_mismatch", f"{warning} {self.rate_advice()}")

    def rate_advice(self) -> str:
        """What to do about :meth:`rate_warning` (the page says it after the warning)."""
        pipe = self._pipeline
        if pipe is not None and pipe.clock_stands_still:
            return "Check the device's firmware."
        return "Stop, and start a session at the device's rate."

    def _watch_range(self) -> None:
        """Say once, as an event, that the IMU sent values beyond what a wrist IMU reads (the
        parser passes them on as missing: the status counts them throughout)."""
        src = self._sources.imu if self._sources is not None else None
        if self._range_said or src is None or not src.parser_stats.out_of_range:
            return
        self._range_said = True
        self._event(
            "sensor_fault",
            "The IMU sends values beyond what a wrist IMU reads (a sensor or firmware fault): "
            "they are taken as missing samples, and stimulation stops while no valid sample "
            "comes. Check the sensor.",
        )

    def _watch_safety(self) -> None:
        """A stop the safety layer made by itself (the stimulator stopped answering or reported
        a fault, stale data, the time limit) ends "FES enabled" and is announced; the session
        goes on recording."""
        safety = self._safety
        if safety is not None and self._fes_enabled and safety.state != SafetyState.ARMED:
            at_stop = safety.stop_latched_at_s
            head, then, rest = safety.stop_reason.partition("; then ")  # (the stop's own)
            said = self._stop_head_said(safety, head, at_stop)
            self._stop_said = (at_stop, head, said)
            self._fes_stopped(f"Stimulation stopped: {said}{then}{rest}.")

    def _stop_head_said(self, safety: SafetyLayer, head: str, at_stop: float) -> str:
        """The words of a stop of the layer's own (``head``: its reason before any "; then"),
        as the session says them: a stale-data stop adds how many frames before it carried no
        value, and loses a delay the layer put on this computer when such frames were received
        after it began (this computer was reading them: the delay was the data's)."""
        pipe = self._pipeline
        came = pipe.frames_without_value_until(at_stop) if pipe is not None else 0
        if pipe is None or not head.startswith("stale sensor data") or not came:
            return head
        # frames kept coming: "stale" alone read as a contradiction of the status, which says
        # the IMU is streaming. Counted up to the stop (this tick comes later), not timed: "the
        # frames arrive" was said of one frame before silence, and not of 60 ms of frames a
        # loaded machine's reader had handed on. "Before the stop", not "since" the layer's
        # newest sample (the 50 Hz control step's, or the arm's). (Frames before the delay
        # began, one before a pause or the rest of a step's sample's own read, leave it)
        if pipe.frames_without_value_until(at_stop, after_s=safety.stop_delay_from_s):
            head = head.removesuffix(safety.stop_delay_clause)
        last = f"the last {came} frames" if came != 1 else "the last frame"
        return f"{head}; {last} before the stop carried no valid value"

    def _stop_reason_said(self, safety: SafetyLayer) -> str:
        """The layer's stop reason, in the words the session announced it with (the status's
        red banner said the layer's own before: a delay put on this computer that the event
        had taken back)."""
        reason = safety.stop_reason
        said = self._stop_said
        head, then, rest = reason.partition("; then ")
        if said is not None and said[0] == safety.stop_latched_at_s and said[1] == head:
            return f"{said[2]}{then}{rest}"
        return reason

    def _valid_data_within(self, seconds: float) -> bool:
        """A sample with a value (not missing) came within the last ``seconds``."""
        pipe = self._pipeline
        newest = pipe.last_valid_host_s if pipe is not None else math.nan
        return self.clock() - newest <= seconds  # (NaN: False)

    @staticmethod
    def _too_few_valid(missing: float) -> str:
        # rounded up: just above the limit reads above it (50.1 % read "50 %: at most 50 %")
        return (
            f"too few valid IMU samples: {math.ceil(100 * missing - 1e-9)} % of those of the "
            f"last {MISSING_WINDOW_S:g} s missing (a failing sensor or radio link)"
        )

    def _tick(self) -> None:
        period = 1.0 / self.config.update_hz
        while not self._halt.wait(max(0.0, self._next_publish_s - self.clock())):
            try:
                self._watch_safety()
                self._watch_rate()
                self._watch_range()
                self._maybe_publish(period)
            except Exception as err:
                self._fail(err)
                return

    def _process(self, frame: Frame) -> None:
        pipe = self._pipeline
        if pipe is None:
            return
        if self._writer is not None:
            with self._buffer_lock:
                self._record_buffer.append(frame)
            last = self._record_last_counter
            if self._record_first_counter is None:
                self._record_first_counter = frame.counter
            elif last is not None and frame.counter <= last:
                # the device restarted (or repeated a frame): the recording's reader appends
                # these rows after the others, so the recording's time goes on from there
                self._record_first_counter -= last + 1 - frame.counter
            self._record_last_counter = frame.counter
        points = pipe.feed(frame)
        if not points:
            return
        safety, controller, fes = self._safety, self._controller, self.config.fes
        control_dt = 1.0 / self.config.control_hz
        for point in points:
            # A control step needs a measured sample: a missing one (a gap, or a frame whose
            # values are not numbers: a failing sensor that still sends well-formed frames)
            # only advances the tracker. Nothing then reaches the safety layer, which stops
            # the output once its newest sample is stale (150 ms): frozen estimates must not
            # drive the controller, nor the frames' arrival keep the output going.
            # (within a microsecond: k/100 + 0.02 compared with (k+2)/100 fell short by a
            # rounding error in some steps (4 of 500 over 10 s), which came 30 ms apart, not 20)
            due = point.t_s + 1e-6 >= self._next_control_s and math.isfinite(point.raw)
            if safety is not None and controller is not None and self._fes_enabled and due:
                # on a fixed cadence, so the steps keep control_hz on average at any sensor
                # rate (125 Hz: 16 and 24 ms apart; "the step's time plus 20 ms" gave every
                # 24 ms, 41.7 Hz); restarted from this step after a pause (no burst)
                cadence = self._next_control_s + control_dt
                self._next_control_s = cadence if cadence > point.t_s else point.t_s + control_dt
                missing = pipe.recent_missing_fraction
                if missing > MAX_MISSING_FOR_FES:
                    # valid samples keep coming, but too few for the tracker's power: a stop,
                    # as when none comes (the controller is not stepped on it). Said as the
                    # ticker says a stop of the layer's own: what latched (a device fault the
                    # monitor found may have come first)
                    if safety.state == SafetyState.ARMED:
                        safety.stop(self._too_few_valid(missing))
                        self._watch_safety()
                else:
                    decision = controller.step(point.estimate.tremor_power, point.t_s)
                    safety.step(decision.command, sensor_time_s=point.host_time_s)
            u_f = pw = 0.0
            stimulating = False
            if safety is not None and fes is not None:
                applied = safety.applied
                if applied.active:
                    stimulating = True
                    u_f = fes.mapping.activation(applied)[0]
                    pw = applied.for_channel(fes.flexor.channel).pulse_width_us
            self._account_trial(point, stimulating)
            with self._points_lock:
                pipe.add_point(point, u=u_f, pulse_width_us=pw)
        self._last_host_s = frame.host_time_s
        self.latency.add(self.clock() - frame.host_time_s)

    def _account_trial(self, point: Point, stimulating: bool) -> None:
        trial = self._trial
        if trial is None:
            return
        if self._record_time_s() - trial.start_s >= self.config.trial_settle_s:
            p = point.estimate.tremor_power
            if math.isfinite(p):
                trial.power_sum += p
                trial.power_n += 1
                trial.stimulated_n += int(stimulating)

    def _record_time_s(self) -> float:
        """The present, in s of the recording (its sample index / rate; 0 before it starts)."""
        first, last = self._record_first_counter, self._record_last_counter
        if first is None or last is None:
            return 0.0
        return (last - first + 1) / self.config.source.rate_hz

    def _maybe_publish(self, period_s: float) -> None:
        now = self.clock()
        if now < self._next_publish_s:
            return
        # a fixed cadence (not "period after the last"), so checks every few ms still give
        # update_hz on average; after a stall it restarts from now instead of bursting
        nxt = self._next_publish_s + period_s
        self._next_publish_s = nxt if nxt > now else now + period_s
        pipe = self._pipeline
        if pipe is None or not pipe.ready:
            return
        with self._points_lock:
            points = pipe.take_points()
        last = pipe.last
        self._seq += 1
        latest: dict[str, Any] = {}
        if last is not None:
            e = last.estimate
            latest = {
                "frequency_hz": e.frequency_hz,
                "tremor_power": e.tremor_power,
                "amplitude": e.amplitude,
                "amplitude_deg": (
                    math.degrees(e.amplitude / (2 * math.pi * e.frequency_hz))
                    if pipe.unit == "rad/s" and e.frequency_hz > 0
                    else None
                ),
            }
        if self._safety is not None and self.config.fes is not None:
            applied = self._safety.applied
            u_f, u_e = self.config.fes.mapping.activation(applied)
            latest.update(
                pulse_width_us=applied.for_channel(self.config.fes.flexor.channel).pulse_width_us,
                u_f=u_f,
                u_e=u_e,
            )
        st = self.status(latency=False)
        host_unix = (
            time.time() - (time.monotonic() - self._last_host_s)
            if math.isfinite(self._last_host_s)
            else None
        )
        self.hub.publish(
            {
                "type": "update",
                "seq": self._seq,
                "session_id": self.session_id,
                **points,
                "latest": latest,
                "status": {
                    "state": st["state"],
                    "source": st["source"]["state"],
                    "fes": st["fes"]["state"] if st["fes"] else None,
                    "fes_enabled": self._fes_enabled,
                    "stop_reason": st["fes"]["stop_reason"] if st["fes"] else "",
                    "stop_requested": st["fes"]["stop_requested"] if st["fes"] else False,
                    "stop_confirmed": st["fes"]["stop_confirmed"] if st["fes"] else True,
                    "trial": st["trial"]["index"] if st["trial"] else None,
                    "recording": self._writer is not None,
                },
                "counters": st["counters"],
                "channel": st["channel"],
                "frame_host_unix_s": host_unix,
            }
        )

    def _record_loop(self) -> None:
        while True:
            halted = self._halt.wait(0.1)
            if self._journal is not None:
                self._journal.flush()
            with self._buffer_lock:
                frames, self._record_buffer = self._record_buffer, []
            writer = self._writer
            if writer is not None:
                try:
                    if frames:
                        writer.extend(frames)
                        self._recorded += len(frames)
                    writer.poll()
                except Exception as err:
                    # any failure, a full disk's OSError included: this thread must outlive
                    # it, as it alone writes the stimulation journal (before, an OSError ended
                    # it, silently: later stops, an e-stop's too, never reached the journal)
                    text = (
                        err if isinstance(err, TremorLabError) else f"{type(err).__name__}: {err}"
                    )
                    error = f"recording failed: {text}"
                    if error != self.error:
                        self.error = error
                        log.error("live session %s: %s", self.session_id, error)
                        self._event("recording_failed", error)
            if halted:
                break
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.flush()

    def _event(self, kind: str, message: str) -> None:
        pipe = self._pipeline
        # the newest point's time; before the first (the axis being chosen), the newest
        # frame's (events of the first second had all said 0.0 s)
        if pipe is None:
            t = 0.0
        elif pipe.last is not None:
            t = pipe.last.t_s
        else:
            t = pipe.newest_t_s
        self.hub.publish({"type": "event", "kind": kind, "message": message, "t_s": t})
