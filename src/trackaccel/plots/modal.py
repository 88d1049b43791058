"""Figures of the modal analysis: mode shapes, frequency against model length, receptance.

References
----------
Thesis sections 5.3-5.5, Appendix 2 (mode shapes of the 24-bay model, Figures A2.1-A2.11),
Table 5.1 (frequencies of the 20 to 28 sleeper models), Equation 2.2 (pinned-pinned resonance).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from trackaccel.errors import ParameterError
from trackaccel.model.elements import hermite
from trackaccel.model.modal import ModalResult, SleeperSweep


def _mode_title(res: ModalResult, mode: int) -> str:
    return f"Mode {mode + 1}, {res.frequencies_hz[mode]:.2f} Hz, {res.labels[mode]}"


def _check_mode(res: ModalResult, mode: int) -> int:
    if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)) or not 0 <= mode < res.n_modes:
        raise ParameterError(f"mode must be 0..{res.n_modes - 1} (0-based), got {mode!r}")
    return int(mode)


def sleeper_curve(q: np.ndarray, sl: float, n: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """Deflected line of a three-node sleeper ``q = [w_A, w_c, theta_c, w_B]`` across the track.

    Each half is the cantilever of Table 3.2 (clamped in the centre node, moment-free at the rail
    seat) under a tip load, whose exact deflection is ``w_c + theta_c s + d (3 (s/sl)^2 -
    (s/sl)^3) / 2`` with ``d`` the tip displacement relative to the rigid centre.

    Returns
    -------
    y : ndarray [m] (from rail A at ``-sl`` to rail B at ``+sl``)
    w : ndarray [same unit as q]
    """
    s = np.linspace(0.0, sl, n)
    g = (3 * (s / sl) ** 2 - (s / sl) ** 3) / 2
    wA, wc, th, wB = (float(v) for v in q)
    right = wc + th * s + (wB - wc - th * sl) * g
    left = wc - th * s + (wA - wc + th * sl) * g
    y = np.concatenate([-s[::-1], s[1:]])
    w = np.concatenate([left[::-1], right[1:]])
    return y, w


def _rail_curve(res: ModalResult, phi: np.ndarray, rail: str, pts: int = 16) -> tuple[np.ndarray, np.ndarray]:
    n = res.n_sleepers or 0
    L = float(res.spacing or 1.0)
    w = np.zeros(n + 2)
    t = np.zeros(n + 2)
    for i in range(n):
        w[i + 1] = phi[res.dof(f"rail{rail}_w[{i}]")]
        t[i + 1] = phi[res.dof(f"rail{rail}_theta[{i}]")]
    xs, ws = [], []
    xi = np.linspace(0.0, 1.0, pts, endpoint=False)
    N = hermite(xi, L)
    for e in range(n + 1):
        u = np.array([w[e], t[e], w[e + 1], t[e + 1]])
        xs.append(e * L + xi * L)
        ws.append(u @ N)
    xs.append(np.array([(n + 1) * L]))
    ws.append(np.array([0.0]))
    return np.concatenate(xs), np.concatenate(ws)


def plot_mode_shape(res: ModalResult, mode: int = 0, *, title: str | None = None) -> Figure:
    """The shape of one mode.

    For the system: rail A and B vertical displacement along the track (Hermite-interpolated
    between the nodes, clamped ends), the sleepers' rail-seat and centre nodes, the wheels at
    their positions, and a bar chart of the vehicle DOFs. For the free sleeper: its deflected
    line across the track. Shapes are scaled to a largest translation of 1.

    Parameters
    ----------
    res : ModalResult
    mode : int
        0-based mode index (the thesis's "Mode 1" is ``mode=0``).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    Thesis Appendix 2 (Figures A2.1-A2.11), section 5.4.
    """
    mode = _check_mode(res, mode)
    phi = res.shape(mode).copy()
    is_rot = np.array([("theta" in s) or ("pitch" in s) or ("roll" in s) for s in res.dof_labels])
    scale = np.max(np.abs(phi[~is_rot])) if np.any(~is_rot) else np.max(np.abs(phi))
    phi = phi / (scale if scale > 0 else 1.0)
    if res.component == "sleeper":
        fig = Figure(figsize=(7.0, 3.6), layout="constrained")
        ax = fig.add_subplot()
        sl = res.sleeper_half_length
        y, w = sleeper_curve(phi, sl)
        ax.axhline(0.0, color="0.7", lw=1, label="undeformed")
        ax.plot(y, w, lw=2, label="mode shape")
        ax.plot([-sl, 0.0, sl], [phi[0], phi[1], phi[3]], "o", color="C3", label="nodes (rail seats, centre)")
        ax.set_xlabel("position across the track y [m] (rail A at -sl, rail B at +sl)")
        ax.set_ylabel("displacement (normalised)")
        ax.set_title(title or "Free sleeper: " + _mode_title(res, mode))
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
        return fig

    fig = Figure(figsize=(10.0, 6.5), layout="constrained")
    gs = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(gs[0, :])
    n = res.n_sleepers or 0
    L = float(res.spacing or 1.0)
    xs = (np.arange(n) + 1.0) * L
    for rail, col in (("A", "C0"), ("B", "C1")):
        x, w = _rail_curve(res, phi, rail)
        ax.plot(x, w, color=col, lw=1.8, label=f"rail {rail}")
        seat = [phi[res.dof(f"sleeper_w{rail}[{i}]")] for i in range(n)]
        ax.plot(xs, seat, "s", color=col, ms=4, mfc="none", label=f"sleeper seat {rail}")
    centre = [phi[res.dof(f"sleeper_wc[{i}]")] for i in range(n)]
    ax.plot(xs, centre, "^", color="C2", ms=4, label="sleeper centre")
    wx = res.wheel_x or ()
    for k, x_wheel in enumerate(wx):
        lab = f"wheel{k + 1}"
        if lab in res.dof_labels:
            ax.plot([x_wheel], [phi[res.dof(lab)]], "o", color="C0" if k % 2 == 0 else "C1", ms=8, alpha=0.6,
                    label=f"wheels on rail {'AB'[k]}" if k < 2 else None)
    ax.axhline(0.0, color="0.8", lw=0.8)
    ax.set_xlim(0, (n + 1) * L)
    ax.set_xlabel("position along the track x [m] (clamped rail ends at 0 and %.2f m)" % ((n + 1) * L))
    ax.set_ylabel("displacement (normalised)")
    ax.set_title(title or _mode_title(res, mode))
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax.grid(True, alpha=0.3)

    veh = [i for i, s in enumerate(res.dof_labels) if not s.startswith(("rail", "sleeper"))]
    axv = fig.add_subplot(gs[1, :2])
    if veh:
        names = [res.dof_labels[i] for i in veh]
        vals = phi[veh]
        axv.bar(range(len(veh)), vals, color=["C4" if is_rot[i] else "C5" for i in veh])
        axv.set_xticks(range(len(veh)), names, rotation=45, ha="right", fontsize=7)
        axv.axhline(0.0, color="0.5", lw=0.8)
        axv.set_ylabel("vehicle DOF (m or rad, normalised)")
        axv.set_title("vehicle degrees of freedom", fontsize=9)
    # a sleeper near the middle, across the track
    axs_ = fig.add_subplot(gs[1, 2])
    if n:
        i = int(np.argmax([abs(phi[res.dof(f"sleeper_wA[{k}]")]) + abs(phi[res.dof(f"sleeper_wB[{k}]")])
                           + abs(phi[res.dof(f"sleeper_wc[{k}]")]) for k in range(n)]))
        q = np.array([phi[res.dof(f"sleeper_wA[{i}]")], phi[res.dof(f"sleeper_wc[{i}]")],
                      phi[res.dof(f"sleeper_theta[{i}]")], phi[res.dof(f"sleeper_wB[{i}]")]])
        y, w = sleeper_curve(q, res.sleeper_half_length)
        axs_.plot(y, w, color="C2")
        axs_.plot([-res.sleeper_half_length, 0, res.sleeper_half_length], q[[0, 1, 3]], "o", color="C2")
        axs_.axhline(0.0, color="0.8", lw=0.8)
        axs_.set_title(f"sleeper {i} (largest motion), across", fontsize=9)
        axs_.set_xlabel("y [m]")
    return fig


def plot_frequency_vs_sleepers(sweep: SleeperSweep, modes: Sequence[int] | None = None) -> Figure:
    """Natural frequencies against the number of sleepers (thesis Table 5.1), and their change.

    Parameters
    ----------
    sweep : SleeperSweep
        From :func:`trackaccel.model.modal.frequency_vs_sleepers`.
    modes : sequence of int, optional
        0-based modes to draw (default all in the sweep).

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    Thesis section 5.3, Table 5.1.
    """
    F = sweep.frequencies_hz
    sel = list(range(F.shape[1])) if modes is None else [int(m) for m in modes]
    for m in sel:
        if not 0 <= m < F.shape[1]:
            raise ParameterError(f"modes: {m} is outside 0..{F.shape[1] - 1}")
    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ns = sweep.n_sleepers
    for m in sel:
        lab = f"{m + 1}: {sweep.labels[-1][m]}"
        ax1.plot(ns, F[:, m], "o-", ms=3, label=lab)
    ax1.set_yscale("log")
    ax1.set_ylabel("natural frequency [Hz]")
    ax1.set_title("Natural frequencies against model length (bays = sleepers + 1)")
    ax1.legend(fontsize=7, ncol=2, loc="best")
    ax1.grid(True, which="both", alpha=0.3)
    rc = sweep.relative_change() * 100.0
    for m in sel:
        ax2.plot(ns[1:], rc[:, m], "o-", ms=3)
    ax2.set_yscale("symlog", linthresh=1e-3)
    ax2.set_xlabel("number of sleepers")
    ax2.set_ylabel("|change from one sleeper fewer| [%]")
    ax2.grid(True, which="both", alpha=0.3)
    return fig


def plot_receptance(
    freqs: np.ndarray,
    H: np.ndarray | dict[str, np.ndarray],
    *,
    marks: dict[str, float] | None = None,
    title: str | None = None,
) -> Figure:
    """Receptance magnitude [m/N] against frequency, with vertical marks (e.g. Equation 2.2).

    Parameters
    ----------
    freqs : ndarray [Hz]
    H : ndarray of complex, or dict label -> ndarray
        From :func:`trackaccel.model.modal.receptance`.
    marks : dict label -> frequency [Hz], optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    Thesis Equation 2.2 (pinned-pinned resonance).
    """
    curves = H if isinstance(H, dict) else {"receptance": H}
    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for lab, h in curves.items():
        ax.semilogy(freqs, np.abs(h), label=lab)
    for k, (lab, f) in enumerate((marks or {}).items()):
        ax.axvline(f, color=f"C{k + 3}", ls="--", lw=1, label=f"{lab} {f:.0f} Hz")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|receptance| [m/N]")
    ax.set_title(title or "Rail receptance")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return fig
