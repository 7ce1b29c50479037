"""Tuned mass dampers coupled to a linear arm model as extra degrees of freedom.

A TMD is a proof mass ``m`` on a spring ``k`` and a damper ``c`` that travels along a direction
fixed to its host segment (forearm or palm) at a position along it. With ``L`` its lever arms
(:class:`~tremorlab.biomech.linear.Attachment`), ``T_c`` those of the directions in which the
mass is simply carried, and ``u`` its travel relative to the host, the kinetic energy
``½ m (Lᵀ q̇ + u̇)² + ½ m Σ_c (T_cᵀ q̇)²`` and the potential ``½ k u²`` give the coupled model
(:func:`couple`)::

    M' = [[M + m (L Lᵀ + Σ_c T_c T_cᵀ), m L], [m Lᵀ, m]],  C' = diag(C, c),  K' = diag(K, k).

Eliminating ``u`` at frequency ω, each TMD adds to the host's dynamic stiffness the impedance
``Z(ω) L Lᵀ`` with ``Z = −ω² m (k + jωc) / (k + jωc − ω² m)`` (:func:`absorber_impedance`).
:class:`ReducedHost` uses that with the Woodbury identity, so the optimiser evaluates a whole
population of designs without re-solving the arm: for absorbers sharing one attachment the wrist
response is ``y = y₀ − g Z b / (1 + Z a)`` (scalars per frequency; ``Z`` the sum of their
impedances), and a small (G, G) batched solve for G distinct attachments.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tremorlab.biomech.linear import Attachment, FloatArray, LinearModel
from tremorlab.errors import AnalysisError

__all__ = [
    "TMD",
    "ReducedHost",
    "absorber_impedance",
    "couple",
]

ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, slots=True)
class TMD:
    """One absorber.

    Attributes
    ----------
    mass_kg : float, kg
    stiffness_n_per_m : float, N/m
    damping_ns_per_m : float, N·s/m
    attachment : Attachment (host segment, position and lever arms)
    """

    mass_kg: float
    stiffness_n_per_m: float
    damping_ns_per_m: float
    attachment: Attachment

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise AnalysisError(f"expected a TMD mass > 0 kg, found {self.mass_kg!r}")
        for label, value in (
            ("stiffness_n_per_m", self.stiffness_n_per_m),
            ("damping_ns_per_m", self.damping_ns_per_m),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise AnalysisError(f"expected a TMD {label} >= 0, found {value!r}")

    @classmethod
    def from_tuning(
        cls, mass_kg: float, frequency_hz: float, damping_ratio: float, attachment: Attachment
    ) -> "TMD":
        """A TMD tuned to ``frequency_hz`` (Hz) with damping ratio ``c / (2 sqrt(k m))``.

        Raises
        ------
        AnalysisError
            If the frequency is not above 0 Hz (0 Hz would be a loose mass, with no spring
            for the damping ratio to refer to) or the damping ratio is negative.
        """
        if not (math.isfinite(frequency_hz) and frequency_hz > 0):
            raise AnalysisError(f"expected a TMD frequency above 0 Hz, found {frequency_hz!r}")
        if not (math.isfinite(damping_ratio) and damping_ratio >= 0):
            raise AnalysisError(f"expected a TMD damping ratio >= 0, found {damping_ratio!r}")
        w = 2.0 * math.pi * frequency_hz
        return cls(mass_kg, mass_kg * w**2, 2.0 * damping_ratio * mass_kg * w, attachment)

    @property
    def frequency_hz(self) -> float:
        """Tuned frequency ``sqrt(k / m) / 2π``, Hz."""
        return math.sqrt(self.stiffness_n_per_m / self.mass_kg) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """The absorber's own damping ratio ``c / (2 sqrt(k m))`` (Den Hartog's convention)."""
        if self.stiffness_n_per_m == 0:
            return math.inf if self.damping_ns_per_m > 0 else 0.0
        return self.damping_ns_per_m / (2.0 * math.sqrt(self.stiffness_n_per_m * self.mass_kg))


def absorber_impedance(
    omega_rad_s: npt.ArrayLike,
    mass_kg: npt.ArrayLike,
    stiffness_n_per_m: npt.ArrayLike,
    damping_ns_per_m: npt.ArrayLike,
) -> ComplexArray:
    """Dynamic stiffness a TMD adds at its base, N/m: ``−ω² m s / (s − ω² m)``, s = k + jωc.

    Broadcasts: ``omega`` (n_f,) against parameters of shape (...,) gives (..., n_f).
    """
    w = np.asarray(omega_rad_s, dtype=np.float64)
    m = np.asarray(mass_kg, dtype=np.float64)[..., None]
    k = np.asarray(stiffness_n_per_m, dtype=np.float64)[..., None]
    c = np.asarray(damping_ns_per_m, dtype=np.float64)[..., None]
    # Real arithmetic (a complex division per element is the optimiser's hot spot):
    # s / (s − ω²m) = [k (k − ω²m) + ω²c² − j ω³ c m] / [(k − ω²m)² + ω²c²]
    w2m = w**2 * m
    wc = w * c
    km = k - w2m
    den = km * km + wc * wc
    scale = -w2m / den
    out = np.empty(np.broadcast_shapes(w2m.shape, k.shape, wc.shape), dtype=np.complex128)
    out.real = scale * (k * km + wc * wc)
    out.imag = scale * (-wc * w2m)
    return out


def _check_attachment(model: LinearModel, attachment: Attachment) -> None:
    if len(attachment.normal_m_per_rad) != model.n_dof:
        raise AnalysisError(
            f"expected lever arms for the model's {model.n_dof} DOF, "
            f"found {len(attachment.normal_m_per_rad)}"
        )


def couple(model: LinearModel, tmds: Sequence[TMD]) -> LinearModel:
    """The model with each TMD as an extra DOF (its travel relative to the host, m)."""
    n, na = model.n_dof, len(tmds)
    m_aug = np.zeros((n + na, n + na))
    c_aug = np.zeros_like(m_aug)
    k_aug = np.zeros_like(m_aug)
    m_aug[:n, :n] = model.mass
    c_aug[:n, :n] = model.damping
    k_aug[:n, :n] = model.stiffness
    for i, t in enumerate(tmds):
        _check_attachment(model, t.attachment)
        lever = t.attachment.normal
        carried = t.attachment.carried
        j = n + i
        m_aug[:n, :n] += t.mass_kg * (np.outer(lever, lever) + carried.T @ carried)
        m_aug[:n, j] = m_aug[j, :n] = t.mass_kg * lever
        m_aug[j, j] = t.mass_kg
        k_aug[j, j] = t.stiffness_n_per_m
        c_aug[j, j] = t.damping_ns_per_m
    return LinearModel(
        dof_names=(*model.dof_names, *(f"tmd{i + 1}" for i in range(na))),
        mass=m_aug,
        damping=c_aug,
        stiffness=k_aug,
        input_dof=model.input_dof,
        output_dof=model.output_dof,
        description=f"{model.description} + {na} TMD",
    )


class ReducedHost:
    """The host's response at the attachment points, precomputed for fast TMD evaluation.

    Parameters
    ----------
    model : LinearModel
    attachments : N attachments, one per TMD
    frequency_hz : (n_f,) grid, Hz
    carried_masses_kg : (N,) or None
        Masses whose rigid carry (``m Σ_c T_c T_cᵀ``) is folded into the host; None when the
        masses change between evaluations (the carry then enters as extra columns with the
        rigid-mass impedance ``−ω² m``). Absorbers sharing one attachment always fold in their
        total when ``total_mass_kg`` is given.
    force : (n,) generalised force (default a unit torque at the input DOF)
    """

    def __init__(
        self,
        model: LinearModel,
        attachments: Sequence[Attachment],
        frequency_hz: npt.ArrayLike,
        *,
        carried_masses_kg: Sequence[float] | None = None,
        total_mass_kg: float | None = None,
        force: npt.ArrayLike | None = None,
    ) -> None:
        for a in attachments:
            _check_attachment(model, a)
        self.frequency_hz = np.asarray(frequency_hz, dtype=np.float64).reshape(-1)
        self.omega = 2.0 * np.pi * self.frequency_hz
        self.n_tmd = len(attachments)
        # Group absorbers by identical lever arms: they act on the host through one column.
        keys: list[tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]] = []
        self.group_of = np.zeros(self.n_tmd, dtype=np.intp)
        for i, a in enumerate(attachments):
            key = (a.normal_m_per_rad, a.carried_m_per_rad)
            if key not in keys:
                keys.append(key)
            self.group_of[i] = keys.index(key)
        self.n_groups = len(keys)
        columns = [np.asarray(k[0], dtype=np.float64) for k in keys]
        mass = np.array(model.mass, dtype=np.float64)
        self.carry_columns: list[tuple[int, FloatArray]] = []  # (group, lever) carried per eval
        fixed = carried_masses_kg is not None or (self.n_groups == 1 and total_mass_kg is not None)
        for g, (_, carried) in enumerate(keys):
            vecs = np.asarray(carried, dtype=np.float64).reshape(-1, model.n_dof)
            if not vecs.size:
                continue
            if fixed:
                members = np.flatnonzero(self.group_of == g)
                if carried_masses_kg is not None:
                    m_g = float(sum(carried_masses_kg[int(i)] for i in members))
                else:
                    m_g = float(total_mass_kg or 0.0)
                mass += m_g * vecs.T @ vecs
            else:
                self.carry_columns += [(g, v) for v in vecs]
        u = np.column_stack(columns + [v for _, v in self.carry_columns])  # (n, n_cols)
        host = LinearModel(
            model.dof_names, mass, model.damping, model.stiffness, model.input_dof, model.output_dof
        )
        d = host.dynamic_stiffness(self.frequency_hz)
        # An undamped host is singular exactly at its resonances, where the coupled system is
        # not: evaluate the host a hair (1e-9 relative) away there; the output is continuous.
        singular = np.linalg.cond(d) > 1e13
        if np.any(singular):
            nudged = np.where(singular, self.frequency_hz * (1.0 + 1e-9), self.frequency_hz)
            self.omega = 2.0 * np.pi * nudged
            d = host.dynamic_stiffness(nudged)
        f = model.unit_input() if force is None else np.asarray(force, dtype=np.float64)
        e = np.zeros(model.n_dof)
        e[model.index(model.output_dof)] = 1.0
        rhs = np.broadcast_to(np.column_stack([f, u]), (d.shape[0], model.n_dof, 1 + u.shape[1]))
        x = np.linalg.solve(d, rhs.astype(np.complex128))  # D⁻¹ [F, U], one batched solve
        xt = np.linalg.solve(np.swapaxes(d, 1, 2), np.broadcast_to(e, d.shape[:2])[..., None])
        self.y0 = x[:, :, 0] @ e  # (n_f,) eᵀ D⁻¹ F: the bare host's output
        self.b = np.einsum("ic,fi->fc", u, x[:, :, 0])  # (n_f, n_cols) Uᵀ D⁻¹ F
        self.g = np.einsum("fi,ic->fc", xt[:, :, 0], u)  # (n_f, n_cols) eᵀ D⁻¹ U
        self.a = np.einsum("ic,fid->fcd", u, x[:, :, 1:])  # (n_f, n_cols, n_cols) Uᵀ D⁻¹ U
        self._gb = self.g[:, 0] * self.b[:, 0]
        self._a0 = self.a[:, 0, 0]
        self._w2 = self.omega**2
        self._work: tuple[FloatArray, ...] | None = None

    def output(
        self,
        mass_kg: npt.ArrayLike,
        stiffness_n_per_m: npt.ArrayLike,
        damping_ns_per_m: npt.ArrayLike,
    ) -> ComplexArray:
        """Output DOF response with the TMDs, (P, n_f), for P designs given as (P, N) arrays."""
        m = np.atleast_2d(np.asarray(mass_kg, dtype=np.float64))
        k = np.atleast_2d(np.asarray(stiffness_n_per_m, dtype=np.float64))
        c = np.atleast_2d(np.asarray(damping_ns_per_m, dtype=np.float64))
        if self.n_groups == 1 and not self.carry_columns:
            zt = self._summed_impedance(m, k, c)  # parallel absorbers at one point add up
            return np.asarray(self.y0 - self._gb * zt / (1.0 + zt * self._a0), dtype=np.complex128)
        z = absorber_impedance(self.omega, m, k, c)  # (P, N, n_f)
        n_p = z.shape[0]
        zcols = np.zeros((n_p, self.n_groups + len(self.carry_columns), self.omega.size), complex)
        for g in range(self.n_groups):
            zcols[:, g] = z[:, self.group_of == g].sum(axis=1)
        for j, (g, _) in enumerate(self.carry_columns):
            m_g = m[:, self.group_of == g].sum(axis=1)
            zcols[:, self.n_groups + j] = -(self.omega[None] ** 2) * m_g[:, None]
        zc = np.moveaxis(zcols, 1, 2)  # (P, n_f, n_cols)
        # (I + Z A) x = Z b, y = y0 − g·x  (Woodbury with Z diagonal)
        lhs = np.eye(zc.shape[-1])[None, None] + zc[..., :, None] * self.a[None]
        sol = np.linalg.solve(lhs, (zc * self.b[None])[..., None])[..., 0]
        return np.asarray(self.y0[None] - np.einsum("fc,pfc->pf", self.g, sol), complex)

    def _summed_impedance(self, m: FloatArray, k: FloatArray, c: FloatArray) -> ComplexArray:
        """``Σ_i Z_i`` (P, n_f) in real arithmetic, in reused buffers (the optimiser's hot loop)."""
        shape = (m.shape[0], m.shape[1], self.omega.size)
        if self._work is None or self._work[0].shape != shape:
            self._work = tuple(np.empty(shape) for _ in range(4))
        w2m, wc, km, den = self._work
        np.multiply(self._w2, m[..., None], out=w2m)
        np.multiply(self.omega, c[..., None], out=wc)
        np.subtract(k[..., None], w2m, out=km)
        # Z = −ω²m [k (k − ω²m) + ω²c² − j ω³ c m] / [(k − ω²m)² + ω²c²]
        np.multiply(wc, wc, out=wc)  # wc now holds ω²c²
        np.multiply(km, km, out=den)
        den += wc
        np.divide(w2m, den, out=den)  # den now holds ω²m / den
        np.multiply(km, k[..., None], out=km)
        km += wc
        km *= den
        re = -km.sum(axis=1)
        # imaginary part: ω²m/den · ω c · ω²m; rebuild ω c from ω²c² (c >= 0)
        np.sqrt(wc, out=wc)
        wc *= w2m
        wc *= den
        im = wc.sum(axis=1)
        out = np.empty(re.shape, dtype=np.complex128)
        out.real, out.imag = re, im
        return out
