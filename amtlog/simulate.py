"""A drive-line simulator of the seed paper's test bed, with sensors sampled like a TCU.

Motor (55 kW induction, ~1500 rpm synchronous) -> dry clutch (eq. (1)/(10), optional wear
offset) -> gear (i_g, eta_g) -> output side of equivalent inertia J_eq = J_out + J_in i_g^2,
loaded by a constant resistance torque that is static until the drive torque exceeds it.

The physics is integrated at ``integ_dt_s`` (<= 1 ms); the sensors are then made the way a TCU
makes them (see docs/recordings.md): tone-wheel speeds are the mean speed over the last tooth
period, change only at a tooth edge, read 0 until two edges have passed after standstill and
again after 0.5 s without an edge; the recorder samples them at 100 Hz.  Everything is
deterministic for a given seed.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtlog import __version__, units
from amtlog.config import PAPER_RATIOS, ClutchCurve
from amtlog.io.fileio import atomic_write
from amtlog.recording import Recording, Stream

TONE_WHEEL_TIMEOUT_S = 0.5
MOTOR_SYNC_RPM = 1500.0
MOTOR_STIFFNESS_NM_PER_RAD_S = 170.0  # ~355 N*m rated at 20 rpm slip (55 kW)
MOTOR_MAX_TORQUE_NM = 900.0
J_OUT_KGM2 = 140.0
J_IN_KGM2 = 0.135
J_MOTOR_KGM2 = 1.2
EPOCH_NS = 1_765_000_000 * 10**9  # log_time of the first sample (fixed: deterministic files)

TOPIC_SPEEDS = "/tcu/speeds"
TOPIC_CLUTCH = "/tcu/clutch"
TOPIC_GEAR = "/tcu/gear"
TOPIC_TORQUE = "/bed/torque"


@dataclass(frozen=True)
class StartupSpec:
    """One start-up: gear, constant load torque at the output (N*m), clutch ramp rate (mm/s)."""

    gear: int
    load_nm: float
    ramp_mm_s: float = 1.0
    j_out_kgm2: float = J_OUT_KGM2
    abort_after_s: float | None = None  # open the clutch this long after the ramp starts
    breakaway_nm: float | None = None  # static friction above the running load (None: = load)


GLITCH_KINDS = ("65535", "zero", "spike")
GLITCH_CHANNELS = (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED)
GLITCH_SEED_TAG = 0x6C1  # glitches draw from their own stream: the clean draws stay as they were


@dataclass(frozen=True)
class Departures:
    """Ways the simulated bed departs from the estimator's model, each at a chosen severity.

    The defaults are the clean bed (the simulator's output is then what it always was); the laws
    are in docs/simulate.md.

    - ``compliance_hz``: the output side is two masses, the transmission side (its share of
      J_eq ``compliance_output_share``, output tone wheel on it) and the load, joined by a
      spring (damping ratio ``compliance_damping_ratio``) whose free-free mode is this (Hz).
    - ``viscous_frac``: T_L = T0 + c*w with c*w_lock = ``viscous_frac`` * T0, w_lock the
      nominal lock-up output speed (synchronous motor speed / i_g).
    - ``stribeck_frac``: T_L = T0 + (Ts - T0) exp(-(w/w_s)^2), Ts = (1 + frac) T0 also the
      breakaway, w_s = ``stribeck_speed_rad_s`` at the output.
    - ``clock_offset_s``: the clutch-position topic's time stamps are this much late (> 0) or
      early (< 0) against the speed topics; the positions themselves are sampled as before.
    - ``clutch_scale`` / ``kiss_offset_mm``: the true clutch's coefficients are scaled and its
      kiss point shifted; the bed file (:func:`bed_toml`) keeps the nominal curve.
    - ``efficiency_slope``: eta = eta0 - k T_c / T_max (T_c the clutch torque, T_max
      ``SimConfig.max_clutch_torque_nm``); the bed file keeps eta0.
    - ``speed_quantum_rpm``: the recorder logs the three speed channels rounded to this
      quantum (rpm; 0 = not rounded), as a CAN signal of that resolution would carry them.
    - ``speed_filter_s``: the three speed channels are logged through a first-order low-pass
      of this time constant (s; 0 = unfiltered), as a TCU that smooths its speed signals
      before it sends them would log them: each reading lags the shaft by about this much.
    - ``glitches``: that many bad samples per start-up on ``glitch_channel``, during the slip
      (breakaway to lock-up): ``65535`` (a bus error value, rpm), ``zero`` (a dropout) or
      ``spike`` (the reading plus ``glitch_spike_rpm``).
    """

    compliance_hz: float | None = None
    compliance_output_share: float = 0.2
    compliance_damping_ratio: float = 0.05
    viscous_frac: float = 0.0
    stribeck_frac: float = 0.0
    stribeck_speed_rad_s: float = 2.0
    clock_offset_s: float = 0.0
    clutch_scale: float = 1.0
    kiss_offset_mm: float = 0.0
    efficiency_slope: float = 0.0
    speed_quantum_rpm: float = 0.0
    speed_filter_s: float = 0.0
    glitches: int = 0
    glitch_kind: str = "65535"
    glitch_channel: str = units.OUTPUT_SPEED
    glitch_spike_rpm: float = 200.0

    def __post_init__(self) -> None:
        if self.compliance_hz is not None and not self.compliance_hz > 0:
            raise ValueError("compliance_hz must be > 0")
        if not 0.0 < self.compliance_output_share < 1.0:
            raise ValueError("compliance_output_share must be between 0 and 1")
        if self.compliance_damping_ratio < 0:
            raise ValueError("compliance_damping_ratio must be >= 0")
        if self.viscous_frac < 0 or self.stribeck_frac < 0:
            raise ValueError("viscous_frac and stribeck_frac must be >= 0")
        if not 0.0 <= self.efficiency_slope < 1.0:
            raise ValueError("efficiency_slope must be in [0, 1)")
        if self.stribeck_speed_rad_s <= 0:
            raise ValueError("stribeck_speed_rad_s must be > 0")
        if self.clutch_scale <= 0:
            raise ValueError("clutch_scale must be > 0")
        if self.glitches < 0:
            raise ValueError("glitches must be >= 0")
        if not self.speed_quantum_rpm >= 0:
            raise ValueError("speed_quantum_rpm must be >= 0")
        if not self.speed_filter_s >= 0:
            raise ValueError("speed_filter_s must be >= 0")
        if self.glitch_kind not in GLITCH_KINDS:
            raise ValueError(f"glitch kind must be one of {', '.join(GLITCH_KINDS)}")
        if self.glitch_channel not in GLITCH_CHANNELS:
            raise ValueError(f"glitch channel must be one of {', '.join(GLITCH_CHANNELS)}")

    @property
    def active(self) -> bool:
        return self != Departures()


def true_clutch(cfg: SimConfig) -> ClutchCurve:
    """The clutch the physics uses: ``cfg.clutch`` with the clutch-curve departures applied."""
    d, c = cfg.departures, cfg.clutch
    if d.clutch_scale == 1.0 and d.kiss_offset_mm == 0.0:
        return c
    k1, k2, k3 = c.coefficients
    s = d.clutch_scale
    return ClutchCurve(
        (k1 * s, k2 * s, k3 * s), c.kiss_point_mm + d.kiss_offset_mm, c.wear_offset_mm
    )


def clutch_stamp_s(cfg: SimConfig) -> float:
    """Time stamp of a clutch-position sample minus that of its speed sample (s)."""
    return cfg.clutch_phase_s + cfg.departures.clock_offset_s


@dataclass(frozen=True)
class SimConfig:
    """What to simulate: the start-ups, the true drive line and clutch, sensors, departures from
    the estimator's model and the seed."""

    startups: tuple[StartupSpec, ...]
    clutch: ClutchCurve = field(default_factory=ClutchCurve)  # the true clutch, wear included
    ratios: Mapping[int, float] = field(default_factory=lambda: dict(PAPER_RATIOS))
    efficiency: Mapping[int, float] = field(
        default_factory=lambda: dict.fromkeys(PAPER_RATIOS, 0.9)
    )
    j_in_kgm2: float = J_IN_KGM2
    j_motor_kgm2: float = J_MOTOR_KGM2
    output_teeth: int = 60
    input_teeth: int = 40
    sample_dt_s: float = 0.01
    integ_dt_s: float = 0.0005
    clutch_phase_s: float = 0.003  # clutch topic sampled this much after the speeds
    position_noise_mm: float = 0.005
    position_quantum_mm: float = 0.01
    motor_speed_noise_rpm: float = 0.5
    torque_noise_nm: float = 1.0
    kiss_tests: int = 0  # neutral kiss-point tests before the start-ups
    kiss_ramp_mm_s: float = 0.3
    clutch_torque: bool = False  # add the efficiency instrument's clutch/output torque channels
    hold_torque_factor: float = 2.0  # ramp stops where eta*i*T_c reaches this x the load
    max_clutch_torque_nm: float = 600.0
    hold_s: float = 1.5
    idle_s: float = 1.0
    seed: int = 0
    departures: Departures = field(default_factory=Departures)


@dataclass(frozen=True)
class Simulation:
    """A simulated recording: sample instants, canonical channels and the truth."""

    config: SimConfig
    t: NDArray[np.float64]  # sample instants of the speed topic (s)
    samples: dict[str, NDArray[np.float64]]  # canonical channel -> values at ``t`` (+ phase)
    truth: dict[str, Any]


# --- physics ----------------------------------------------------------------------------------


class _Trace:
    """High-rate arrays of the true state, appended step by step."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.x: list[float] = []
        self.wm: list[float] = []
        self.wi: list[float] = []
        self.wo: list[float] = []
        self.wl: list[float] = []  # the load's speed (= wo unless the drive line is compliant)
        self.gear: list[int] = []
        self.tc: list[float] = []
        self.to: list[float] = []


@dataclass(frozen=True)
class _Load:
    """The output side of one start-up: its load law and, if compliant, its two masses."""

    running_nm: float  # T0
    static_nm: float | None  # breakaway above T0 (None: the drive must exceed T0)
    viscous_nm_s_rad: float = 0.0
    stribeck_speed_rad_s: float = 0.0  # 0: no Stribeck term
    j_gear_kgm2: float = 0.0  # two-mass: transmission side (0: rigid)
    j_load_kgm2: float = 0.0
    stiffness_nm_rad: float = 0.0
    damping_nm_s_rad: float = 0.0

    def torque(self, w: float) -> float:
        """Load torque (N*m) at output speed ``w`` (rad/s) once moving."""
        t = self.running_nm
        if self.viscous_nm_s_rad:
            t += self.viscous_nm_s_rad * w
        if self.stribeck_speed_rad_s and self.static_nm is not None:
            t += (self.static_nm - self.running_nm) * math.exp(
                -((w / self.stribeck_speed_rad_s) ** 2)
            )
        return t


def _load_model(cfg: SimConfig, sp: StartupSpec, j_eq: float) -> _Load:
    d = cfg.departures
    i = cfg.ratios[sp.gear]
    w_lock = MOTOR_SYNC_RPM * math.pi / 30.0 / i
    static = sp.breakaway_nm
    if d.stribeck_frac and static is None:
        static = sp.load_nm * (1.0 + d.stribeck_frac)
    kw: dict[str, float] = {}
    if d.compliance_hz is not None:
        j1 = d.compliance_output_share * j_eq
        j2 = j_eq - j1
        j_red = j1 * j2 / j_eq
        k = (2.0 * math.pi * d.compliance_hz) ** 2 * j_red
        kw = {
            "j_gear_kgm2": j1,
            "j_load_kgm2": j2,
            "stiffness_nm_rad": k,
            "damping_nm_s_rad": 2.0 * d.compliance_damping_ratio * math.sqrt(k * j_red),
        }
    return _Load(
        running_nm=sp.load_nm,
        static_nm=static,
        viscous_nm_s_rad=d.viscous_frac * sp.load_nm / w_lock,
        stribeck_speed_rad_s=d.stribeck_speed_rad_s if d.stribeck_frac else 0.0,
        **kw,
    )


def _breakaway_clutch_torque(load_nm: float, eta0: float, i: float, cfg: SimConfig) -> float:
    """Clutch torque T with eta(T)*i*T = load (eta falls with T under ``efficiency_slope``)."""
    k = cfg.departures.efficiency_slope / cfg.max_clutch_torque_nm
    if k == 0.0:
        return load_nm / (eta0 * i)
    return (eta0 - math.sqrt(eta0 * eta0 - 4.0 * k * load_nm / i)) / (2.0 * k)


def _integrate(cfg: SimConfig) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:  # noqa: C901 (the step loop in one function: a call per step would cost)
    c = true_clutch(cfg)
    dt = cfg.integ_dt_s
    w_sync = MOTOR_SYNC_RPM * math.pi / 30.0
    # the TCU moves to where it knows the kiss point is (new clutch, nominal curve)
    kp_known = cfg.clutch.kiss_point_mm
    x_open = kp_known - 3.0
    x_approach = kp_known - 0.3
    eff_k = cfg.departures.efficiency_slope / cfg.max_clutch_torque_nm
    k1, k2, k3 = c.coefficients
    x_engage = c.engage_mm

    def clutch_torque(x: float) -> float:
        """``c.torque_nm`` for one position, in plain floats (the same operations, so the same
        bits; a numpy call per step was half the simulation's time)."""
        d = x - x_engage
        if not d > 0.0:
            return 0.0
        return d * (k1 + d * (k2 + d * k3))

    fast = 20.0  # mm/s, actuator's fast stroke
    tr = _Trace()
    # "xp": actuator position at the start of the current step; the clutch torque of a step is
    # taken at the step's mid position, so the simulated torque does not lead the recorded one
    state = {"t": 0.0, "x": x_open, "xp": x_open, "wm": w_sync - 0.05, "wi": 0.0, "wo": 0.0}
    truth_starts: list[dict[str, Any]] = []
    truth_kiss: list[dict[str, Any]] = []

    def motor_torque(wm: float) -> float:
        return max(
            -MOTOR_MAX_TORQUE_NM,
            min(MOTOR_MAX_TORQUE_NM, MOTOR_STIFFNESS_NM_PER_RAD_S * (w_sync - wm)),
        )

    def record(gear: int, tc: float, to: float) -> None:
        tr.t.append(state["t"])
        tr.x.append(state["x"])
        tr.wm.append(state["wm"])
        tr.wi.append(state["wi"])
        tr.wo.append(state["wo"])
        tr.wl.append(state.get("wl", state["wo"]))
        tr.gear.append(gear)
        tr.tc.append(tc)
        tr.to.append(to)

    def move_x(target: float, rate: float) -> bool:
        """Move the actuator towards target; True once there."""
        x = state["x"]
        state["xp"] = x
        step = rate * dt
        if abs(target - x) <= step:
            state["x"] = target
            return True
        state["x"] = x + math.copysign(step, target - x)
        return False

    def neutral_step(brake_nm: float) -> None:
        """Gear in neutral: input shaft free with drag (plus a brake), output coasts."""
        cap = clutch_torque(0.5 * (state["x"] + state["xp"]))
        state["xp"] = state["x"]
        drag = 0.3 + 0.01 * state["wi"] + brake_nm
        wm, wi = state["wm"], state["wi"]
        tm = motor_torque(wm)
        if cap > 0 and wi >= wm - 1e-9 and cap >= abs(tm - J_MOTOR_KGM2 * 0):
            # locked in neutral: motor carries the input shaft
            acc = (tm - drag) / (cfg.j_motor_kgm2 + cfg.j_in_kgm2)
            wm = wi = wm + acc * dt
            tc = drag + cfg.j_in_kgm2 * acc
        else:
            tc = cap
            wm = wm + (tm - cap) / cfg.j_motor_kgm2 * dt
            if wi <= 0.0 and cap <= drag:
                wi = 0.0
            else:
                wi = max(0.0, wi + (cap - drag) / cfg.j_in_kgm2 * dt)
            if cap > 0 and wi >= wm:
                wi = wm
        state["wm"], state["wi"] = wm, wi
        state["t"] += dt
        record(0, tc, 0.0)

    def eta_at(gear: int, torque: float) -> float:
        eta = cfg.efficiency[gear]
        return eta - eff_k * abs(torque) if eff_k else eta

    def locked_step(gear: int, tm: float, resist: float, j: float) -> tuple[float, float, float]:
        """Clutch locked: the motor (torque ``tm``) drives the output inertia ``j`` against
        ``resist``; returns eta, the output's acceleration and the clutch torque it takes."""
        i = cfg.ratios[gear]
        eta = eta_at(gear, tm)
        acc = (eta * i * tm - resist) / (j + eta * i * i * cfg.j_motor_kgm2)
        return eta, acc, tm - cfg.j_motor_kgm2 * i * acc

    def geared_step(gear: int, ld: _Load, j_eq: float, locked: bool) -> bool:
        """One step in gear; returns whether the clutch is locked after it."""
        if ld.j_gear_kgm2:
            return two_mass_step(gear, ld, locked)
        i = cfg.ratios[gear]
        breakaway = ld.static_nm
        cap = clutch_torque(0.5 * (state["x"] + state["xp"]))
        state["xp"] = state["x"]
        wm, wo = state["wm"], state["wo"]
        tm = motor_torque(wm)
        load = ld.torque(wo)
        if locked:
            eta, acc, tc = locked_step(gear, tm, load, j_eq)
            if tc <= cap:
                wo = wo + acc * dt
                wm = i * wo
                state["wm"], state["wo"], state["wi"] = wm, wo, i * wo
                state["t"] += dt
                record(gear, tc, eta * i * tc)
                return True
            locked = False
        tc = cap
        drive = eta_at(gear, cap) * i * cap
        static = wo <= 0.0 and drive <= (load if breakaway is None else breakaway)
        wo = 0.0 if static else max(0.0, wo + (drive - load) / j_eq * dt)
        wm = wm + (tm - cap) / cfg.j_motor_kgm2 * dt
        if cap > 0 and i * wo >= wm:
            wm = i * wo
            locked = True
        state["wm"], state["wo"], state["wi"] = wm, wo, i * wo
        state["t"] += dt
        record(gear, tc, drive)
        return locked

    def two_mass_step(gear: int, ld: _Load, locked: bool) -> bool:
        """A step of the compliant output side: the transmission-side mass j1 (output tone
        wheel) drives the load mass j2 through the spring; state "wo" is j1's speed, "wl" the
        load's, "tw" the spring's twist (rad).  Semi-implicit Euler (speeds, then twist) keeps
        the undamped mode from growing."""
        i = cfg.ratios[gear]
        j1, j2, k, cd = ld.j_gear_kgm2, ld.j_load_kgm2, ld.stiffness_nm_rad, ld.damping_nm_s_rad
        threshold = ld.running_nm if ld.static_nm is None else ld.static_nm
        cap = clutch_torque(0.5 * (state["x"] + state["xp"]))
        state["xp"] = state["x"]
        wm, w1, w2, tw = state["wm"], state["wo"], state["wl"], state["tw"]
        tm = motor_torque(wm)
        spring = k * tw + cd * (w1 - w2)
        if locked:
            eta, acc, tc = locked_step(gear, tm, spring, j1)
            if tc <= cap:
                w1 = w1 + acc * dt
                w2 = load_side(ld, w2, spring, threshold, j2)
                state["wm"], state["wo"], state["wi"], state["wl"] = i * w1, w1, i * w1, w2
                state["tw"] = tw + (w1 - w2) * dt
                state["t"] += dt
                record(gear, tc, eta * i * tc)
                return True
            locked = False
        tc = cap
        drive = eta_at(gear, cap) * i * cap
        if w1 <= 0.0 and w2 <= 0.0 and drive <= threshold:
            # at rest: the spring carries the drive torque quasi-statically (the load side is
            # held by its static friction, the mode far faster than the clutch ramp)
            w1 = w2 = 0.0
            tw = drive / k
        elif drive <= 0.0 and w2 <= 0.0:
            w1 = w2 = tw = 0.0  # clutch open and the load stopped: the drive line parks
        else:
            w1 = w1 + (drive - spring) / j1 * dt
            w2 = load_side(ld, w2, spring, threshold, j2)
            tw = tw + (w1 - w2) * dt
        wm = wm + (tm - cap) / cfg.j_motor_kgm2 * dt
        if cap > 0 and i * w1 >= wm:
            wm = i * w1
            locked = True
        state["wm"], state["wo"], state["wi"], state["wl"], state["tw"] = wm, w1, i * w1, w2, tw
        state["t"] += dt
        record(gear, tc, drive)
        return locked

    def load_side(ld: _Load, w2: float, spring: float, threshold: float, j2: float) -> float:
        if w2 <= 0.0 and spring <= threshold:
            return 0.0
        return max(0.0, w2 + (spring - ld.torque(w2)) / j2 * dt)

    def wait(seconds: float, fn: Any) -> None:
        n = round(seconds / dt)
        for _ in range(n):
            fn()

    # settle at standstill
    wait(0.5, lambda: neutral_step(0.0))
    for _ in range(cfg.kiss_tests):
        t0 = state["t"]
        # approach to 1 mm before the known kiss point, then the slow ramp
        while not move_x(kp_known - 1.0, fast):
            neutral_step(0.0)
        t_ramp = state["t"]
        t_cross = None
        t_turn = None
        while state["wi"] < state["wm"] - 1e-9 or clutch_torque(state["x"]) <= 0:
            move_x(kp_known + 6.0, cfg.kiss_ramp_mm_s)
            if t_cross is None and state["x"] >= c.engage_mm:
                t_cross = state["t"]
            neutral_step(0.0)
            if t_turn is None and state["wi"] > 0:
                t_turn = state["t"]
        while not move_x(x_open, fast):
            neutral_step(0.0)
        while state["wi"] > 0:
            neutral_step(10.0)
        wait(cfg.idle_s, lambda: neutral_step(0.0))
        truth_kiss.append(
            {
                "t_start_s": t0,
                "t_ramp_start_s": t_ramp,
                "ramp_mm_s": cfg.kiss_ramp_mm_s,
                "kiss_point_mm": c.engage_mm,
                "t_kiss_s": t_cross,
                "t_input_turns_s": t_turn,
            }
        )
    for k, sp in enumerate(cfg.startups):
        i = cfg.ratios[sp.gear]
        eta = cfg.efficiency[sp.gear]
        j_eq = sp.j_out_kgm2 + cfg.j_in_kgm2 * i * i
        ld = _load_model(cfg, sp, j_eq)
        if ld.j_gear_kgm2:
            state["wl"], state["tw"] = state["wo"], 0.0
        t_gear = state["t"]
        locked = False
        w_lock = None

        def step(sp: StartupSpec = sp, j_eq: float = j_eq, ld: _Load = ld) -> None:
            nonlocal locked
            locked = geared_step(sp.gear, ld, j_eq, locked)

        def moving() -> bool:
            return state["wo"] > 0.0 or state.get("wl", 0.0) > 0.0

        wait(0.3, step)
        while not move_x(x_approach, fast):
            step()
        t_ramp = state["t"]
        x_ramp = state["x"]
        t_cap = min(sp.load_nm * cfg.hold_torque_factor / (eta * i), cfg.max_clutch_torque_nm)
        x_hold = c.position_mm(t_cap)
        t_break = None
        t_lock = None
        aborted = False
        load_key = "wl" if ld.j_gear_kgm2 else "wo"  # breakaway: the load starts to move
        while not locked:
            move_x(x_hold, sp.ramp_mm_s)
            was_static = state[load_key] <= 0.0
            step()
            if t_break is None and was_static and state[load_key] > 0.0:
                t_break = state["t"] - dt
            if sp.abort_after_s is not None and state["t"] - t_ramp >= sp.abort_after_s:
                aborted = True
                break
            if state["t"] - t_ramp > 60.0:
                aborted = True
                break
        if locked:
            t_lock = state["t"]
            w_lock = state.get("wl", state["wo"])
            while not move_x(kp_known + 8.0, fast):
                step()
            wait(cfg.hold_s, step)
        t_open = state["t"]
        while not move_x(x_open, fast):
            step()
        locked = False
        while moving():
            step()
        t_stop = state["t"]
        wait(0.3, step)
        wait(cfg.idle_s, lambda: neutral_step(0.0))
        torque_break = _breakaway_clutch_torque(ld.static_nm or sp.load_nm, eta, i, cfg)
        x_break = c.position_mm(torque_break)
        # the breakaway instant, to sub-step precision: where eta*i*T_c(x(t)) = T_load on the ramp
        t_break_exact = t_ramp + (x_break - x_ramp) / sp.ramp_mm_s if t_break is not None else None
        truth_starts.append(
            {
                "index": k,
                "gear": sp.gear,
                "ratio": i,
                "efficiency": eta,
                "load_torque_nm": sp.load_nm,
                "inertia_kgm2": j_eq,
                "ramp_mm_s": sp.ramp_mm_s,
                "t_gear_s": t_gear,
                "t_ramp_start_s": t_ramp,
                "t_breakaway_s": t_break_exact,
                "x_breakaway_mm": x_break if t_break is not None else None,
                "clutch_torque_breakaway_nm": torque_break,
                "t_lockup_s": t_lock,
                "t_open_s": t_open,
                "t_stop_s": t_stop,
                "status": "aborted" if aborted else "ok",
                **_departure_truth(cfg, ld, eta, torque_break, w_lock),
            }
        )
    arrays = {
        "t": np.asarray(tr.t),
        "x": np.asarray(tr.x),
        "wm": np.asarray(tr.wm),
        "wi": np.asarray(tr.wi),
        "wo": np.asarray(tr.wo),
        "wl": np.asarray(tr.wl),
        "gear": np.asarray(tr.gear, dtype=np.float64),
        "tc": np.asarray(tr.tc),
        "to": np.asarray(tr.to),
    }
    return arrays, {"startups": truth_starts, "kiss_tests": truth_kiss}


def _departure_truth(
    cfg: SimConfig, ld: _Load, eta0: float, torque_break: float, w_lock: float | None
) -> dict[str, Any]:
    """Per-start-up truth of the departures (nothing for a clean bed)."""
    d = cfg.departures
    out: dict[str, Any] = {}
    if d.compliance_hz is not None:
        out.update(
            mode_hz=d.compliance_hz,
            inertia_gear_side_kgm2=ld.j_gear_kgm2,
            inertia_load_side_kgm2=ld.j_load_kgm2,
            stiffness_nm_per_rad=ld.stiffness_nm_rad,
            damping_nm_s_per_rad=ld.damping_nm_s_rad,
        )
    if d.viscous_frac:
        out["viscous_nm_s_per_rad"] = ld.viscous_nm_s_rad
        out["load_at_lockup_nm"] = ld.torque(w_lock) if w_lock is not None else None
        out["output_speed_at_lockup_rad_s"] = w_lock
    if d.stribeck_frac:
        out["static_load_nm"] = ld.static_nm
        out["stribeck_speed_rad_s"] = ld.stribeck_speed_rad_s
    if d.efficiency_slope:
        out["efficiency_at_breakaway"] = eta0 - (
            d.efficiency_slope / cfg.max_clutch_torque_nm * torque_break
        )
    return out


# --- sensors ----------------------------------------------------------------------------------


def tone_wheel(
    t: NDArray[np.float64],
    w: NDArray[np.float64],
    teeth: int,
    sample_t: NDArray[np.float64],
    phase_rad: float = 0.0,
) -> NDArray[np.float64]:
    """TCU reading (rad/s) at ``sample_t`` of a tone wheel on a shaft turning at ``w(t)``.

    Each reading is the mean speed over the last tooth period; it changes only at a tooth edge,
    is held between edges, reads 0 until two edges have passed after standstill and again
    after 0.5 s without an edge.
    """
    dtheta = np.diff(t) * 0.5 * (w[1:] + w[:-1])
    theta = np.concatenate([[0.0], np.cumsum(dtheta)]) + phase_rad
    # a tone wheel cannot tell direction: a shaft swinging back counts no edge until it passes
    # the furthest tooth again (a no-op for a shaft that never turns backwards)
    theta = np.maximum.accumulate(theta)
    pitch = 2.0 * math.pi / teeth
    k = np.floor(theta / pitch)
    edges: list[NDArray[np.float64]] = []
    inc = np.nonzero(np.diff(k) > 0)[0]
    if inc.size:
        # an integration step may hold more than one edge at high speed
        n_in = (k[inc + 1] - k[inc]).astype(np.int64)
        rep = np.repeat(inc, n_in)
        first = np.repeat(k[inc] + 1, n_in) + (
            np.arange(rep.size) - np.repeat(np.cumsum(n_in) - n_in, n_in)
        )
        ang = first * pitch
        th0, th1 = theta[rep], theta[rep + 1]
        frac = (ang - th0) / np.maximum(th1 - th0, 1e-300)
        edges.append(t[rep] + frac * (t[rep + 1] - t[rep]))
    e = np.concatenate(edges) if edges else np.empty(0)
    ev_t: list[NDArray[np.float64]] = []
    ev_v: list[NDArray[np.float64]] = []
    if e.size:
        period = np.diff(e, prepend=-np.inf)
        valid = period <= TONE_WHEEL_TIMEOUT_S
        ev_t.append(e)
        ev_v.append(np.where(valid, pitch / np.where(valid, period, 1.0), 0.0))
        nxt = np.append(e[1:], np.inf)
        lapse = nxt - e > TONE_WHEEL_TIMEOUT_S
        ev_t.append(e[lapse] + TONE_WHEEL_TIMEOUT_S)
        ev_v.append(np.zeros(int(lapse.sum())))
    if not ev_t:
        return np.zeros(sample_t.size)
    et = np.concatenate(ev_t)
    ev = np.concatenate(ev_v)
    order = np.argsort(et, kind="stable")
    et, ev = et[order], ev[order]
    idx = np.searchsorted(et, sample_t, side="right") - 1
    return np.where(idx >= 0, ev[np.clip(idx, 0, None)], 0.0)


def _sample(
    t: NDArray[np.float64], y: NDArray[np.float64], at: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.asarray(np.interp(at, t, y), dtype=np.float64)


def simulate(cfg: SimConfig) -> Simulation:
    """Run the bed and its sensors; return the sampled channels and the truth."""
    for sp in cfg.startups:
        if sp.gear not in cfg.ratios or sp.gear not in cfg.efficiency:
            raise ValueError(f"gear {sp.gear} has no ratio/efficiency in the simulation config")
    if cfg.integ_dt_s > 0.001:
        raise ValueError("integ_dt_s must be <= 1 ms")
    rng = np.random.default_rng(cfg.seed)
    hi, events = _integrate(cfg)
    end = hi["t"][-1]
    ts = np.arange(0.0, end - cfg.clutch_phase_s - 1e-9, cfg.sample_dt_s)
    samples: dict[str, NDArray[np.float64]] = {}
    to_rpm = 30.0 / math.pi
    samples[units.MOTOR_SPEED] = _sample(hi["t"], hi["wm"], ts) * to_rpm + rng.normal(
        0.0, cfg.motor_speed_noise_rpm, ts.size
    )
    samples[units.INPUT_SPEED] = (
        tone_wheel(hi["t"], hi["wi"], cfg.input_teeth, ts, rng.uniform(0, 2 * math.pi)) * to_rpm
    )
    samples[units.OUTPUT_SPEED] = (
        tone_wheel(hi["t"], hi["wo"], cfg.output_teeth, ts, rng.uniform(0, 2 * math.pi)) * to_rpm
    )
    xs = _sample(hi["t"], hi["x"], ts + cfg.clutch_phase_s) + rng.normal(
        0.0, cfg.position_noise_mm, ts.size
    )
    q = cfg.position_quantum_mm
    samples[units.CLUTCH_POSITION] = np.round(xs / q) * q if q > 0 else xs
    gi = np.searchsorted(hi["t"], ts, side="right") - 1
    samples[units.GEAR] = hi["gear"][np.clip(gi, 0, None)]
    if cfg.clutch_torque:
        samples[units.CLUTCH_TORQUE] = _sample(hi["t"], hi["tc"], ts) + rng.normal(
            0.0, cfg.torque_noise_nm, ts.size
        )
        samples[units.OUTPUT_TORQUE] = _sample(hi["t"], hi["to"], ts) + rng.normal(
            0.0, cfg.torque_noise_nm * 10, ts.size
        )
    dep = cfg.departures
    _filter_speeds(cfg, ts, samples)
    if dep.glitches:
        _add_glitches(cfg, ts, samples, events["startups"])
    _round_speeds(cfg, samples)
    c = true_clutch(cfg)
    truth: dict[str, Any] = {
        "amtlog_version": __version__,
        "seed": cfg.seed,
        "duration_s": float(ts[-1]),
        "clutch": {
            "coefficients": list(c.coefficients),
            "kiss_point_mm": c.kiss_point_mm,
            "wear_offset_mm": c.wear_offset_mm,
            "engage_mm": c.engage_mm,
        },
        "output_teeth": cfg.output_teeth,
        "input_teeth": cfg.input_teeth,
        "j_in_kgm2": cfg.j_in_kgm2,
        "clutch_phase_s": cfg.clutch_phase_s,
        **events,
    }
    if dep.active:
        truth["departures"] = _departures_doc(cfg)
    return Simulation(cfg, ts, samples, truth)


SENSOR_DEPARTURES = (
    "clock_offset_s",
    "speed_quantum_rpm",
    "speed_filter_s",
    "glitches",
    "glitch_kind",
    "glitch_channel",
    "glitch_spike_rpm",
)


def with_sensor_departures(sim: Simulation, **changes: Any) -> Simulation:
    """``sim`` as its recorder would have logged it with other sensor departures (the fields
    in ``SENSOR_DEPARTURES``): the physics is not run again, so a clean simulation can be
    reused for every clock offset and glitch setting.  The result is what :func:`simulate`
    gives for the changed config; ``sim`` must have no glitches of its own.
    """
    bad = sorted(set(changes) - set(SENSOR_DEPARTURES))
    if bad:
        raise ValueError(f"not a sensor departure: {', '.join(bad)}")
    d0 = sim.config.departures
    if d0.glitches or d0.speed_quantum_rpm or d0.speed_filter_s:
        raise ValueError(
            "the simulation already has glitches, rounded speeds or filtered speeds; "
            "start from one without"
        )
    cfg = replace(sim.config, departures=replace(sim.config.departures, **changes))
    samples = {k: v.copy() for k, v in sim.samples.items()}
    truth = copy.deepcopy(sim.truth)
    truth.pop("departures", None)
    _filter_speeds(cfg, sim.t, samples)
    if cfg.departures.glitches:
        _add_glitches(cfg, sim.t, samples, truth["startups"])
    _round_speeds(cfg, samples)
    if cfg.departures.active:
        truth["departures"] = _departures_doc(cfg)
    return Simulation(cfg, sim.t, samples, truth)


def _departures_doc(cfg: SimConfig) -> dict[str, Any]:
    """The truth document's ``departures``: every departure's setting and the nominal (bed)
    values it departs from."""
    d = cfg.departures
    doc = {k: v for k, v in asdict(d).items()}
    doc["clock_offset_ms"] = d.clock_offset_s * 1e3
    doc["clutch_stamp_s"] = clutch_stamp_s(cfg)
    doc["nominal_clutch"] = {
        "coefficients": list(cfg.clutch.coefficients),
        "kiss_point_mm": cfg.clutch.kiss_point_mm,
        "wear_offset_mm": cfg.clutch.wear_offset_mm,
    }
    doc["efficiency_torque_max_nm"] = cfg.max_clutch_torque_nm
    return doc


def _filter_speeds(
    cfg: SimConfig, ts: NDArray[np.float64], samples: dict[str, NDArray[np.float64]]
) -> None:
    """The speed channels through a first-order low-pass of time constant ``speed_filter_s``
    (in place), discretised exactly for a reading held between samples: y_k = a y_(k-1) +
    (1 - a) x_k with a = exp(-dt_k / tau), started at the first reading."""
    tau = cfg.departures.speed_filter_s
    if tau <= 0 or ts.size == 0:
        return
    a = np.exp(-np.diff(ts, prepend=ts[0]) / tau)
    for ch in GLITCH_CHANNELS:
        x = samples[ch]
        y = np.empty_like(x)
        acc = float(x[0])
        for k, (ak, xk) in enumerate(zip(a.tolist(), x.tolist(), strict=True)):
            acc = ak * acc + (1.0 - ak) * xk
            y[k] = acc
        samples[ch] = y


def _round_speeds(cfg: SimConfig, samples: dict[str, NDArray[np.float64]]) -> None:
    """The speed channels as logged with ``speed_quantum_rpm`` resolution (in place)."""
    q = cfg.departures.speed_quantum_rpm
    if q > 0:
        for ch in GLITCH_CHANNELS:
            samples[ch] = np.round(samples[ch] / q) * q


def _add_glitches(
    cfg: SimConfig,
    ts: NDArray[np.float64],
    samples: dict[str, NDArray[np.float64]],
    starts: list[dict[str, Any]],
) -> None:
    """Put ``glitches`` bad samples into every start-up's slip (strictly between breakaway and
    lock-up, where the channel reads more than 0), on their own random stream; each start-up's
    truth lists them under ``glitches``."""
    d = cfg.departures
    rng = np.random.default_rng([cfg.seed, GLITCH_SEED_TAG])
    ch = samples[d.glitch_channel]
    for st in starts:
        st["glitches"] = []
        t0, t1 = st["t_breakaway_s"], st["t_lockup_s"]
        if t0 is None or t1 is None:
            continue
        # where the channel reads a speed (a dropout on a reading of 0 would be no glitch)
        idx = np.nonzero((ts > t0 + cfg.sample_dt_s) & (ts < t1 - cfg.sample_dt_s) & (ch > 0))[0]
        if idx.size == 0:
            continue
        pick = np.sort(rng.choice(idx, size=min(d.glitches, idx.size), replace=False))
        for j in pick.tolist():
            clean = float(ch[j])
            value = {"65535": 65535.0, "zero": 0.0, "spike": clean + d.glitch_spike_rpm}[
                d.glitch_kind
            ]
            ch[j] = value
            st["glitches"].append(
                {
                    "channel": d.glitch_channel,
                    "kind": d.glitch_kind,
                    "sample_index": j,
                    "t_s": float(ts[j]),
                    "value_rpm": value,
                    "clean_value_rpm": clean,
                }
            )


# --- writers ----------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "null"


def write_csv(sim: Simulation, path: str | Path) -> None:
    """One row per sample instant, canonical column names and units (clutch sampled in phase)."""
    import polars as pl

    cols: dict[str, Any] = {units.TIME: np.round(sim.t, 6)}
    for name, v in sim.samples.items():
        if name == units.CLUTCH_POSITION:
            # a CSV logger samples every channel at the same instant: undo the topic phase
            cfg = sim.config
            v = np.interp(sim.t, sim.t + clutch_stamp_s(cfg), v)
            v = (
                np.round(v / cfg.position_quantum_mm) * cfg.position_quantum_mm
                if cfg.position_quantum_mm
                else v
            )
        cols[name] = v.astype(np.int64) if name == units.GEAR else np.round(v, 6)
    frame = pl.DataFrame(cols)
    atomic_write(path, lambda p: frame.write_csv(p))


def mcap_messages(sim: Simulation) -> list[tuple[str, int, bytes]]:
    """(topic, log_time_ns, JSON payload) in log-time order: the multi-rate layout of a bed."""
    s = sim.samples
    ns = EPOCH_NS + np.round(sim.t * 1e9).astype(np.int64)
    phase_ns = round(clutch_stamp_s(sim.config) * 1e9)
    msgs: list[tuple[str, int, bytes]] = []
    for k in range(sim.t.size):
        msgs.append(
            (
                TOPIC_SPEEDS,
                int(ns[k]),
                (
                    f'{{"motor_speed":{_fmt(s[units.MOTOR_SPEED][k])},'
                    f'"input_speed":{_fmt(s[units.INPUT_SPEED][k])},'
                    f'"output_speed":{_fmt(s[units.OUTPUT_SPEED][k])}}}'
                ).encode(),
            )
        )
        msgs.append(
            (
                TOPIC_CLUTCH,
                int(ns[k]) + phase_ns,
                f'{{"clutch_position":{_fmt(s[units.CLUTCH_POSITION][k])}}}'.encode(),
            )
        )
    gear = s[units.GEAR]
    change = np.nonzero(np.diff(gear, prepend=np.nan) != 0)[0]
    for g in change.tolist():
        msgs.append((TOPIC_GEAR, int(ns[g]), f'{{"gear":{int(gear[g])}}}'.encode()))
    if units.CLUTCH_TORQUE in s:
        for k in range(sim.t.size):
            msgs.append(
                (
                    TOPIC_TORQUE,
                    int(ns[k]),
                    (
                        f'{{"clutch_torque":{_fmt(s[units.CLUTCH_TORQUE][k])},'
                        f'"output_torque":{_fmt(s[units.OUTPUT_TORQUE][k])}}}'
                    ).encode(),
                )
            )
    msgs.sort(key=lambda m: m[1])
    return msgs


_SCHEMAS = {
    TOPIC_SPEEDS: ["motor_speed", "input_speed", "output_speed"],
    TOPIC_CLUTCH: ["clutch_position"],
    TOPIC_GEAR: ["gear"],
    TOPIC_TORQUE: ["clutch_torque", "output_torque"],
}


def write_mcap(
    sim: Simulation,
    path: str | Path,
    compression: str = "zstd",
    chunk_size: int = 256 * 1024,
    message_indexes: bool = True,
) -> None:
    """Multi-rate JSON MCAP: speeds at 100 Hz, clutch 3 ms out of phase, gear on change.

    ``message_indexes=False`` writes chunk indexes but no message index records (a layout
    some loggers produce; the benchmark of chunk layouts uses it).
    """
    from mcap.writer import CompressionType, IndexType, Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
        compression
    ]
    msgs = mcap_messages(sim)

    def writer(p: Path) -> None:
        with p.open("wb") as fh:
            index = IndexType.ALL if message_indexes else IndexType.ALL & ~IndexType.MESSAGE
            w = Writer(fh, chunk_size=chunk_size, compression=comp, index_types=index)
            w.start(profile="", library=f"amtlog {__version__}")
            ids: dict[str, int] = {}
            for topic, fields in _SCHEMAS.items():
                if topic == TOPIC_TORQUE and units.CLUTCH_TORQUE not in sim.samples:
                    continue
                schema = {
                    "type": "object",
                    "properties": {f: {"type": "number"} for f in fields},
                }
                sid = w.register_schema(
                    name=topic.strip("/").replace("/", "."),
                    encoding="jsonschema",
                    data=json.dumps(schema).encode(),
                )
                ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            seq: dict[str, int] = dict.fromkeys(ids, 0)
            for topic, t_ns, data in msgs:
                w.add_message(
                    ids[topic], log_time=t_ns, data=data, publish_time=t_ns, sequence=seq[topic]
                )
                seq[topic] += 1
            w.finish()

    atomic_write(path, writer)


def truth_document(sim: Simulation) -> dict[str, Any]:
    """The truth as JSON (what ``--truth`` writes): the start-ups' true values and the config."""
    doc = dict(sim.truth)
    doc["config"] = {
        k: v
        for k, v in asdict(sim.config).items()
        if k not in ("startups", "clutch", "ratios", "efficiency", "departures")
    }
    doc["config"]["ratios"] = {str(g): r for g, r in sim.config.ratios.items()}
    doc["config"]["efficiency"] = {str(g): e for g, e in sim.config.efficiency.items()}
    return doc


def write_truth(sim: Simulation, path: str | Path) -> None:
    """Write :func:`truth_document` to ``path`` atomically."""
    text = json.dumps(truth_document(sim), indent=2)
    atomic_write(path, lambda p: p.write_text(text + "\n", encoding="utf-8"))


def bed_toml(
    cfg: SimConfig, new_clutch: bool = True, extra: str = "", input_inertia: bool = True
) -> str:
    """A bed file for a simulated bed; with ``new_clutch`` its [clutch] is the unworn clutch."""
    c = cfg.clutch
    wear = 0.0 if new_clutch else c.wear_offset_mm
    ratios = ", ".join(f'"{g}" = {r}' for g, r in cfg.ratios.items())
    eff = ", ".join(f'"{g}" = {e}' for g, e in cfg.efficiency.items())
    coeffs = ", ".join(f"{x}" for x in c.coefficients)
    return (
        "# test bed of the seed paper (HW19710 AMT), as simulated by `amtlog simulate`\n"
        "[transmission]\n"
        f"ratios = {{ {ratios} }}\n"
        + (f"input_inertia_kgm2 = {cfg.j_in_kgm2}\n" if input_inertia else "")
        + f"efficiency = {{ {eff} }}\n\n"
        "[clutch]\n"
        f"coefficients = [{coeffs}]   # mu'*K1, mu'*K2, mu'*K3, N*m/mm^k\n"
        f"kiss_point_mm = {c.kiss_point_mm}\n"
        f"wear_offset_mm = {wear}\n\n"
        "[sensors]\n"
        f"output_teeth = {cfg.output_teeth}\n"
        f"input_teeth = {cfg.input_teeth}\n\n"
        "[sampling]\n"
        f"dt_s = {cfg.sample_dt_s}\n\n"
        "[conveyor]\n"
        "reducer_ratio = 20.0\n"
        "pulley_diameter_m = 1.0\n\n"
        "[limits]\n"
        "max_belt_accel_m_s2 = 0.3\n" + extra
    )


def startup_plan(
    n: int,
    gears: Sequence[int],
    loads_nm: Sequence[float],
    ramps_mm_s: Sequence[float],
) -> tuple[StartupSpec, ...]:
    """``n`` start-ups cycling through the given gears, loads and ramp rates."""
    return tuple(
        StartupSpec(
            gear=gears[k % len(gears)],
            load_nm=loads_nm[k % len(loads_nm)],
            ramp_mm_s=ramps_mm_s[k % len(ramps_mm_s)],
        )
        for k in range(n)
    )


def to_recording(sim: Simulation, dt_s: float = 0.01, path: str = "<simulation>") -> Recording:
    """The recording the MCAP writer would produce, without the file: streams at their native
    instants (clutch position ``clutch_phase_s`` after the speeds, gear on change)."""
    from amtlog.align import align

    s = sim.samples
    streams: dict[str, Stream] = {}
    for name, v in s.items():
        if name == units.CLUTCH_POSITION:
            streams[name] = Stream(sim.t + clutch_stamp_s(sim.config), v)
        elif name == units.GEAR:
            change = np.nonzero(np.diff(v, prepend=np.nan) != 0)[0]
            streams[name] = Stream(sim.t[change], v[change])
        elif name in (units.CLUTCH_TORQUE, units.OUTPUT_TORQUE):
            streams[name] = Stream(sim.t.copy(), v)
        else:
            streams[name] = Stream(sim.t.copy(), v)
    return Recording(
        path=path,
        format="simulation",
        dt_s=dt_s,
        frame=align(streams, dt_s),
        streams=streams,
        channels=(),
    )


_TIME_KEYS = ("t_start_s", "t_ramp_start_s", "t_kiss_s", "t_input_turns_s")


def tile(sim: Simulation, copies: int) -> Simulation:
    """``copies`` back-to-back repeats of ``sim`` (a long recording without simulating it all).

    Each copy starts one sample period after the previous one ends; the truth lists every
    start-up and kiss test of every copy with its times shifted.  The recording ends at rest,
    so the seams are ordinary idle time.
    """
    if copies < 1:
        raise ValueError("copies must be >= 1")
    dt = sim.config.sample_dt_s
    span = float(sim.t[-1]) + dt
    n = sim.t.size
    t = (np.arange(n * copies) * dt).astype(np.float64)
    samples = {k: np.tile(v, copies) for k, v in sim.samples.items()}
    starts: list[dict[str, Any]] = []
    kisses: list[dict[str, Any]] = []
    for c in range(copies):
        off = c * span
        for st in sim.truth["startups"]:
            d = dict(st)
            d["index"] = len(starts)
            for k, v in st.items():
                if k.startswith("t_") and v is not None:
                    d[k] = v + off
            if "glitches" in st:
                d["glitches"] = [
                    {**g, "t_s": g["t_s"] + off, "sample_index": g["sample_index"] + c * n}
                    for g in st["glitches"]
                ]
            starts.append(d)
        for kt in sim.truth["kiss_tests"]:
            d = {k: (v + off if k in _TIME_KEYS and v is not None else v) for k, v in kt.items()}
            kisses.append(d)
    truth = dict(sim.truth)
    truth.update(startups=starts, kiss_tests=kisses, duration_s=float(t[-1]), tiled_copies=copies)
    return Simulation(sim.config, t, samples, truth)
