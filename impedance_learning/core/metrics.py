"""Per-step logs of a trial and the per-trial metrics reported in run.json."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ONSET_EXCLUSION = 0.1  # [s] excluded after each contact onset from the force error
SWITCH_EXCLUSION = 0.005  # [m] excluded on each side of the x = -0.1 m model switch


@dataclass
class TrialLog:
    """Arrays over the steps of one motion: t (n,), X/Xd/Xv/F_c/F_hat (n, 2), E_e (n,) and E_e0 (n,) (with the
    EIN at its initial weights), contact (n,), impedance (n, 12) = O_p, O_v, O_f row-major, R (n, 4) the task
    rotation row-major."""

    t: np.ndarray
    X: np.ndarray
    Xd: np.ndarray
    Xv: np.ndarray
    F_c: np.ndarray
    F_hat: np.ndarray
    E_e: np.ndarray
    E_e0: np.ndarray
    contact: np.ndarray
    force_active: np.ndarray
    impedance: np.ndarray
    R: np.ndarray
    dt: float
    n: int

    @classmethod
    def allocate(cls, n: int, t0: float = 0.0, dt: float = 1e-3) -> "TrialLog":
        z2 = lambda: np.zeros((n, 2))  # noqa: E731
        R = np.tile(np.array([1.0, 0.0, 0.0, 1.0]), (n, 1))
        return cls(t0 + dt * np.arange(n), z2(), z2(), z2(), z2(), z2(), np.zeros(n), np.zeros(n), np.zeros(n, bool),
                   np.zeros(n, bool), np.zeros((n, 12)), R, dt, n)

    def record(self, k: int, s, E_e: float) -> None:
        self.X[k] = s.X
        self.Xd[k] = s.Xd
        self.Xv[k] = s.Xv
        self.F_c[k] = s.F_c
        self.F_hat[k] = s.F_hat
        self.E_e[k] = E_e
        self.E_e0[k] = s.E_e_initial
        self.contact[k] = s.in_contact
        self.force_active[k] = s.force_active
        imp = self.impedance[k]
        imp[0:4] = s.O_p.ravel()
        imp[4:8] = s.O_v.ravel()
        imp[8:12] = s.O_f.ravel()
        if s.R is not None:
            self.R[k] = s.R.ravel()

    def truncate(self, n: int) -> None:
        for name in ("t", "X", "Xd", "Xv", "F_c", "F_hat", "E_e", "E_e0", "contact", "force_active", "impedance", "R"):
            setattr(self, name, getattr(self, name)[:n])
        self.n = n

    def head(self, n: int) -> "TrialLog":
        out = TrialLog(**{k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})
        out.n = n
        return out

    def impedance_at_end(self) -> np.ndarray:
        """M^-1 K, M^-1 B at the last step and M^-1 at the last step with the force loop on (12 values)."""
        if self.n == 0:
            return np.zeros(12)
        out = self.impedance[-1].copy()
        idx = np.flatnonzero(self.force_active)
        if idx.size:
            out[8:12] = self.impedance[idx[-1], 8:12]
        return out

    def force_in_task_frame(self) -> np.ndarray:
        """R^T F_c per step, (n, 2)."""
        R = self.R.reshape(-1, 2, 2)
        return np.einsum("nji,nj->ni", R, self.F_c)


def onset_window(log: TrialLog) -> np.ndarray:
    """The steps within ONSET_EXCLUSION (0.1 s) after each contact onset (the impact)."""
    window = np.zeros(log.n, bool)
    onsets = np.flatnonzero(log.contact & ~np.concatenate(([False], log.contact[:-1])))
    skip = int(round(ONSET_EXCLUSION / log.dt))
    for i in onsets:
        window[i:i + skip] = True
    return window


def force_error_mask(log: TrialLog, x_switch: float | None) -> np.ndarray:
    """The steps of the masked force error (``rms_force_error_masked``): the force loop on (in contact,
    F_d applied), leaving out the 0.1 s after each contact onset and |x - x_switch| < 5 mm."""
    mask = log.force_active & ~onset_window(log)
    if x_switch is not None:
        mask &= np.abs(log.X[:, 0] - x_switch) >= SWITCH_EXCLUSION
    return mask


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x ** 2))) if x.size else None


def liftoff_window(log: TrialLog, y_surface: float | None) -> np.ndarray:
    """The steps after the planned X_d has left the surface y = ``y_surface`` (after its last step below it;
    none if it never enters it or no surface is given): in contact there, the arm is lifting off."""
    out = np.zeros(log.n, bool)
    if y_surface is None or not log.n:
        return out
    inside = np.flatnonzero(log.Xd[:, 1] < y_surface)
    if inside.size:
        out[inside[-1] + 1:] = True
    return out


def trial_metrics(log: TrialLog, F_d, x_switch: float, phase: str, y_surface: float | None = None) -> dict:
    """The per-trial metrics of run.json (SI units); ``y_surface`` is the true surface's height in this trial
    (contact; metrics only).

    ``rms_force_error`` is the RMS of the normal (task-frame y; radial on the crank) force error F_d - F_c
    over every step in contact, nothing left out. ``rms_force_error_outside_switch_liftoff`` is the same
    over every step in contact but the +-5 mm about the model switch and the lift-off (in contact after the
    planned X_d has left the surface: :func:`liftoff_window`), the onset included: the paper's claim for
    Fig. 10 ("the force control errors remain only in a moment when environmental characteristics change
    discontinuously"). Beside them, labelled: ``rms_force_error_masked`` leaves out the windows where the
    errors are largest (the 0.1 s after each onset, +-5 mm around the model switch, the steps where the force
    loop is released), and the error in each region (``..._onset``; ``..._switch`` and ``..._liftoff``
    outside the onset's 0.1 s), and the mean E_e in each (``mean_E_e_onset`` ...) and in the masked steps
    (``mean_E_e_masked``).
    ``mean_E_e_tangential`` is the part of ``mean_E_e``
    (eqs. 24, 49) from the task frame's x component (along the surface; tangential on the crank).
    ``touching_outside_contact`` counts the steps with 0 < |F_c| <= the contact threshold (they are not
    contact), ``rms_force_error_touching`` is the normal force error over every step with |F_c| > 0.
    """
    err = np.linalg.norm(log.Xd - log.X, axis=1)
    m = {
        "t_start": float(log.t[0]) if log.n else None,
        "t_end": float(log.t[-1] + log.dt) if log.n else None,
        "rms_tracking_error": float(np.sqrt(np.mean(err ** 2))) if log.n else None,
        "max_tracking_error": float(err.max()) if log.n else None,
        "rms_force_error": None,
        "rms_force_error_masked": None,
        "peak_force": float(np.linalg.norm(log.F_c, axis=1).max()) if log.n else None,
        "mean_E_e": None,
        "contact_time": float(log.contact.sum() * log.dt),
    }
    normal_err = F_d[1] - log.force_in_task_frame()[:, 1] if log.n else np.zeros(0)
    touching = np.linalg.norm(log.F_c, axis=1) > 0.0  # any force at all (contact needs |F_c| > threshold)
    m["touching_outside_contact"] = int(np.count_nonzero(touching & ~log.contact))
    m["rms_force_error_touching"] = _rms(normal_err[touching]) if touching.any() else None
    if log.contact.any():
        contact = log.contact
        surface = phase == "contact"
        switch = (np.abs(log.X[:, 0] - x_switch) < SWITCH_EXCLUSION) if surface else np.zeros(log.n, bool)
        liftoff = liftoff_window(log, y_surface if surface else None)
        onset = onset_window(log)
        masked = force_error_mask(log, x_switch if surface else None)
        m["rms_force_error"] = _rms(normal_err[contact])
        m["max_force_error"] = float(np.abs(normal_err[contact]).max())
        if surface:
            m["rms_force_error_outside_switch_liftoff"] = _rms(normal_err[contact & ~switch & ~liftoff])
        m["rms_force_error_masked"] = _rms(normal_err[masked])
        regions = {"onset": contact & onset, "switch": contact & switch & ~onset,
                   "liftoff": contact & liftoff & ~onset}
        for name, region in regions.items():
            m[f"rms_force_error_{name}"] = _rms(normal_err[region])
            m[f"mean_E_e_{name}"] = float(log.E_e[region].mean()) if region.any() else None
        if masked.any():
            m["mean_normal_force"] = float((F_d[1] - normal_err[masked]).mean())
        m["mean_E_e"] = float(log.E_e[contact].mean())
        m["mean_E_e_masked"] = float(log.E_e[masked].mean()) if masked.any() else None
        R = log.R.reshape(-1, 2, 2)
        tangential = np.einsum("nji,nj->ni", R, log.F_hat - log.F_c)[:, 0]
        m["mean_E_e_tangential"] = float((0.5 * tangential[contact] ** 2).mean())
        m["mean_E_e_initial"] = float(log.E_e0[contact].mean())  # the EIN at its initial weights, same steps
    return m


def drift(errors: list[float]) -> float | None:
    """The largest rise of a trial's error after trial 3 over the best trial before it (Fig. 17: the force
    "gradually converges"); None with fewer than 4 trials."""
    if len(errors) < 4:
        return None
    return max(errors[k] - min(errors[:k]) for k in range(3, len(errors)))
