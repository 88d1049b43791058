"""The model's parameter sections: typed, validated, frozen dataclasses (thesis units, SI).

``[track]``, ``[vehicle]``, ``[contact]``, ``[run]`` and ``[defect]`` of a parameter file, and
:class:`ModelParams` holding one of each. Each field declares its type and range in its annotation
(``Positive``, ``DampingRatio``, ``Annotated[int, Meta(ge=3, le=400)]``, a ``Literal``): the one
check, :func:`trackaccel.schema.check_fields`, runs them with msgspec when an object is built, in
Python or from a file, and names the field (``track.kb: must be >= 0, got -1.0``). Relations
between fields are checked in ``__post_init__``. The presets, :func:`from_dict` and the public
names are in :mod:`trackaccel.model.params` (import from there).

All quantities are SI (kg, m, s, N). Damping is given as a ratio of critical damping of a
documented reference mass, as in the thesis (section 4.11.5, listing TRCRV033); the resolved
damping constants are properties (``c_ballast``, ``c_pad``, ...).

References
----------
Williams (1994), sections 3.2, 3.3, 3.4, 3.6, 4.11, 4.12, 5.5 and Appendix 1.1 (TRCRV033.M).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Annotated, Any, Literal

import numpy as np
from msgspec import Meta

from trackaccel.schema import (
    ALLOW_INF,
    FieldError,
    NonBlankText,
    NonNegative,
    Positive,
    check_fields,
)

G = 9.81  #: gravitational acceleration [m/s^2] (listing TRCRV033: g=9.81)

#: A damping ratio [-]: 0 to 10 times critical.
DampingRatio = Annotated[float, Meta(ge=0, le=10)]
#: A point of a defect profile: (rail "A" or "B", x [m], depth [m] within +-50 mm).
ProfilePoint = tuple[Literal["A", "B"], float, Annotated[float, Meta(ge=-0.05, le=0.05)]]


SLEEPER_INERTIA_FORMS: tuple[str, ...] = ("treig4", "trckv033", "slender-rod")

SleeperInertia = Literal["treig4", "trckv033", "slender-rod"]


def sleeper_centre_inertia(form: str, ms: float, sl: float, fractions: tuple[float, float]) -> float:
    """Rotary inertia of the sleeper centre node [kg m^2] in one of the three printed forms.

    ``treig4``
        Listing TREIG4 (Appendix 1, ``M(15,15)=0.25*ms*sl^2/12``): ``0.25 ms sl^2 / 12``. The
        default: with Table 3.3's nodal masses it reproduces the thesis's free-sleeper modes
        (issue 12; docs/modal.md).
    ``trckv033``
        Listing TRCKV033 (Appendix 1.2, the ``SLEEPER ROT NODE`` line divides by
        ``3/8*ms*sl^2/12``): ``3/8 ms sl^2 / 12``.
    ``slender-rod``
        Section 3.2.6 / Table 3.3: a slender rod (Meriam Table C5, ``m l^2/12``) carrying the
        centre node's mass ``fractions[1] * ms`` over a node length of one third of the sleeper
        length ``2 sl``: ``(fractions[1] ms) (2 sl / 3)^2 / 12``. (Table 3.3 prints
        ``1/4 ms (0.33 sleeper length)^2`` without the ``/12`` that its text's slender rod
        implies; that literal value, 28.8 kg m^2, can be given as ``Js``.)

    The two listing forms use their literal coefficients (0.25, 3/8), which are not the centre
    node's mass fraction in those listings (TREIG4 lumps 3/8 at the centre, TRCKV033 1/4).

    Parameters
    ----------
    form : {"treig4", "trckv033", "slender-rod"}
    ms : float [kg]
        Sleeper mass.
    sl : float [m]
        Centre node to rail-seat node distance.
    fractions : (outer, centre) [-]
        Table 3.3's nodal mass fractions (used by ``slender-rod`` only).

    Returns
    -------
    float [kg m^2]

    References
    ----------
    Williams (1994), section 3.2.6 (Table 3.3), Appendix 1 (TRCKV033, TREIG4).
    """
    if form == "treig4":
        return 0.25 * ms * sl**2 / 12
    if form == "trckv033":
        return 3.0 / 8.0 * ms * sl**2 / 12
    if form == "slender-rod":
        return (ms * fractions[1]) * (2 * sl / 3) ** 2 / 12
    raise FieldError("track.sleeper_inertia", f"must be one of {', '.join(SLEEPER_INERTIA_FORMS)}, got {form!r}",
                     reason="choice", value=form, allowed=SLEEPER_INERTIA_FORMS)


#: Ballast damping ratio of the thesis (section 4.11.5): the mean of ``log10(x0/x2)/2`` over the
#: four peak series of Tables 4.5-4.6 (0.242), read as a fraction of critical. The default.
ZETA_B_THESIS = 0.24
#: The same peaks with the standard logarithmic decrement, ``delta = ln(x0/x2)/2`` and
#: ``zeta = delta/sqrt(4 pi^2 + delta^2)``: 0.088 (inside Mair's 8-18 % quoted in 4.11.5). The
#: better-founded alternative: ``TrackParams(zeta_b=ZETA_B_LOGDEC)``.
ZETA_B_LOGDEC = 0.088


@dataclass(frozen=True)
class TrackParams:
    """Two-rail discretely supported track (thesis section 3.2, Table 4.11.6).

    Attributes
    ----------
    mr : float [kg/m]
        Rail mass per metre (47 kg/m AS rail, section 4.11.1).
    EIr : float [N m^2]
        Rail flexural rigidity (3.19e6, section 4.11.1).
    ms : float [kg]
        Mass of one sleeper (292.6, section 4.11.6).
    EIs : float [N m^2]
        Effective uniform sleeper flexural rigidity (4.00e6; the listing's ``Els=4.00+6`` is a typo).
    sl : float [m]
        Sleeper element length: centre node to rail-seat node (``sl=1.9/2`` of TRCRV033, section
        5.4's 0.95 m; TREIG4's 1.5/2 is the documented alternative).
    sleeper_mass_fractions : tuple of 2 floats [-]
        Fraction of ``ms`` at each outer (rail-seat) node and at the centre node (3/8, 1/4,
        Table 3.3). Must satisfy ``2*outer + centre == 1``.
    sleeper_inertia : {"treig4", "trckv033", "slender-rod"}
        Which printed form gives the sleeper centre node's rotary inertia when ``Js`` is not
        given (:func:`sleeper_centre_inertia`): TREIG4's ``0.25 ms sl^2/12`` (default, 5.50
        kg m^2 for the thesis's sleeper), TRCKV033's ``3/8 ms sl^2/12`` (8.25) or section 3.2.6's
        slender rod ``(ms/4)(2 sl/3)^2/12`` (2.45, the default before issue 12).
    Js : float [kg m^2] or None
        Rotary inertia of the sleeper centre node, if given explicitly: it then overrides
        ``sleeper_inertia``. ``None`` (default) stays ``None`` so that a copy with another
        ``ms``, ``sl`` or form re-derives it; the value in use is :attr:`J_centre`.
    spacing : float [m]
        Sleeper spacing = rail element length ``rl`` (0.66 in the listings).
    n_sleepers : int [-]
        Number of sleepers (23); the model has ``n_sleepers + 1`` bays between clamped rail ends.
    kp : float [N/m]
        Rail pad stiffness (250e6, section 4.11.2). Pads carry tension.
    zeta_p : float [-]
        Pad damping ratio (0.20) of ``2*sqrt(kp*mr*spacing)``.
    kb : float [N/m]
        Ballast/formation stiffness under one rail-seat node (35e6 site 1 as TRCRV033; the fitted
        values are 35, 17 and 43 MN/m for sites 1, 2 and 3/4).
    zeta_b : float [-]
        Ballast damping ratio (0.24, section 4.11.5) of ``2*sqrt(kb*(mr*spacing + ms/2))``.
    kb_ends, zeta_b_ends : tuple of floats
        Optional per-sleeper-end overrides, ``2*n_sleepers`` values ordered sleeper 0 rail A,
        sleeper 0 rail B, sleeper 1 rail A, ... (a void is a small ``kb``). Empty = uniform.
    kp_ends : tuple of floats [N/m]
        Optional per-sleeper-end pad stiffness, ordered as ``kb_ends`` (a worn or missing pad);
        each pad's damping keeps the ratio ``zeta_p`` of its own stiffness. Empty = uniform ``kp``.
    rail_elements_per_bay : int [-]
        Euler-Bernoulli rail elements per bay (1 = the thesis's model, Table 3.1). With ``r > 1``
        each bay is split into ``r`` elements of ``spacing / r`` with Table 3.3's lumped masses on
        that length; sleepers, pads and ballast stay at the bay nodes, and pad and ballast
        damping keep their reference masses (``mr * spacing``). A finer mesh moves the rail's
        pinned-pinned resonance from 0.70 x Equation 2.2 towards it (docs/modal.md) and lowers
        the explicit scheme's stable step (about ``1 / r^2``).
    """

    mr: Positive = 47.0
    EIr: Positive = 3.19e6
    ms: Positive = 292.6
    EIs: Positive = 4.00e6
    sl: Positive = 0.95
    sleeper_mass_fractions: tuple[Positive, Positive] = (0.375, 0.25)
    sleeper_inertia: SleeperInertia = "treig4"
    Js: Positive | None = None
    spacing: Positive = 0.66
    n_sleepers: Annotated[int, Meta(ge=3, le=400)] = 23
    kp: Positive = 250e6
    zeta_p: DampingRatio = 0.20
    kb: NonNegative = 35e6
    zeta_b: DampingRatio = ZETA_B_THESIS
    kb_ends: tuple[NonNegative, ...] = ()
    zeta_b_ends: tuple[DampingRatio, ...] = ()
    kp_ends: tuple[Positive, ...] = ()
    rail_elements_per_bay: Annotated[int, Meta(ge=1, le=32)] = 1

    def __post_init__(self) -> None:
        check_fields(self, "track")  # types and ranges as declared above (trackaccel.schema)
        fr = self.sleeper_mass_fractions
        if abs(2 * fr[0] + fr[1] - 1.0) > 1e-9:
            raise FieldError("track.sleeper_mass_fractions", f"2*outer + centre must be 1, got {2 * fr[0] + fr[1]}",
                             value=fr)
        n = 2 * self.n_sleepers
        for name in ("kb_ends", "zeta_b_ends", "kp_ends"):
            got = len(getattr(self, name))
            if got not in (0, n):
                raise FieldError(f"track.{name}", f"needs 0 or {n} values (2 per sleeper), got {got}",
                                 reason="length", value=getattr(self, name))

    # -- derived -----------------------------------------------------------------------------
    @property
    def J_centre(self) -> float:
        """Sleeper centre node rotary inertia [kg m^2]: ``Js`` if given, else the
        ``sleeper_inertia`` form (:func:`sleeper_centre_inertia`)."""
        if self.Js is not None:
            return float(self.Js)
        return sleeper_centre_inertia(self.sleeper_inertia, self.ms, self.sl, self.sleeper_mass_fractions)

    @property
    def n_bays(self) -> int:
        """Number of bays between the clamped rail ends [-]."""
        return self.n_sleepers + 1

    @property
    def length(self) -> float:
        """Model length between the clamped rail ends [m]."""
        return self.n_bays * self.spacing

    @property
    def m_rail_node(self) -> float:
        """Lumped rail mass at a node [kg] (Table 3.3: mr * spacing)."""
        return self.mr * self.spacing

    @property
    def c_pad(self) -> float:
        """Pad damping constant [N s/m]: ``zeta_p * 2 sqrt(kp * mr * spacing)`` (TRCRV033)."""
        return self.zeta_p * 2.0 * math.sqrt(self.kp * self.m_rail_node)

    def kp_array(self) -> np.ndarray:
        """Pad stiffness per sleeper end, shape (n_sleepers, 2) [N/m]."""
        if self.kp_ends:
            return np.asarray(self.kp_ends, float).reshape(self.n_sleepers, 2)
        return np.full((self.n_sleepers, 2), float(self.kp))

    def cp_array(self) -> np.ndarray:
        """Pad damping per sleeper end [N s/m]: ``zeta_p 2 sqrt(kp_end * mr * spacing)``
        (equal to :attr:`c_pad` everywhere without ``kp_ends``)."""
        if self.kp_ends:
            return self.zeta_p * 2.0 * np.sqrt(self.kp_array() * self.m_rail_node)
        return np.full((self.n_sleepers, 2), self.c_pad)

    def kb_array(self) -> np.ndarray:
        """Ballast stiffness per sleeper end, shape (n_sleepers, 2) [N/m]."""
        if self.kb_ends:
            return np.asarray(self.kb_ends, float).reshape(self.n_sleepers, 2)
        return np.full((self.n_sleepers, 2), float(self.kb))

    def zeta_b_array(self) -> np.ndarray:
        """Ballast damping ratio per sleeper end, shape (n_sleepers, 2) [-]."""
        if self.zeta_b_ends:
            return np.asarray(self.zeta_b_ends, float).reshape(self.n_sleepers, 2)
        return np.full((self.n_sleepers, 2), float(self.zeta_b))

    def cb_array(self) -> np.ndarray:
        """Ballast damping per sleeper end [N s/m]: ``zeta_b 2 sqrt(kb (mr*spacing + ms/2))``.

        The reference mass ``mr + ms/2`` (rail node plus half sleeper) is that of section 5.1,
        TRCRV033 and TRENG3.
        """
        return self.zeta_b_array() * 2.0 * np.sqrt(self.kb_array() * (self.m_rail_node + self.ms / 2))


VehicleKind = Literal["rigid", "three_piece"]


@dataclass(frozen=True)
class VehicleParams:
    """Half a vehicle on one bogie (thesis section 3.3, Table 4.8, TRCKV033).

    Attributes
    ----------
    name : str
        Label.
    kind : {"rigid", "three_piece"}
        ``rigid``: one bogie frame (bounce, pitch, roll) on primary springs at each wheel;
        ``three_piece``: two independent sideframes (bounce, pitch each), one per rail.
    mv : float [kg]
        Half body + bolster, carried by the secondary suspension.
    mb : float [kg]
        Bogie frame mass (rigid) or mass of ONE sideframe (three_piece).
    mu : float [kg]
        Unsprung mass of one wheel (lumped at the wheel node).
    ma : float [kg]
        Axle mass (lumped at the axle centre node).
    axs : float [m]
        Axle spacing (wheelbase).
    EIa : float [N m^2]
        Axle flexural rigidity (12.5e6, TRCRV033).
    axle_half_length : float [m]
        Wheel node to axle centre distance (the listing uses the sleeper's ``sl``).
    ks : float [N/m]
        Primary suspension stiffness per wheel (three_piece: very stiff stand-in, 1000e6).
    zeta_s : float [-]
        Primary damping ratio of ``2 sqrt(ks * mb/2)`` (TRCRV033: 0.2).
    kss : float [N/m]
        Secondary suspension stiffness per side (two springs, at ``+-sss/2``).
    zeta_ss : float [-]
        Secondary damping ratio of ``2 sqrt(kss * mv/2)`` (TRCRV033: 0.2).
    pss, sss : float [m]
        Lateral spacing of the primary and secondary springs (2.1 m).
    I_pitch, I_roll : float [kg m^2] or None
        Bogie (or each sideframe) pitch and roll inertia. ``None``: slender-rod values
        ``mb axs^2/12`` (as TRCKV033) and ``mb pss^2/12``.
    J_axle : float [kg m^2] or None
        Axle centre rotary inertia; ``None``: ``ma * axle_half_length**2 / 12`` (TRCKV033).
    I_body_roll : float [kg m^2] or None
        Roll inertia of the half body (free only in modal analysis); ``None``: TREIG4's
        ``mv sss^2 / 12``, which reproduces the body-roll wavelength of section 5.5 (18 bays at
        110 km/h; a 3.0 x 2.5 m uniform box would give 32.5 bays and put roll below bounce).
    """

    name: str = "aqmh4228"
    kind: VehicleKind = "rigid"
    mv: Positive = 34700.0
    mb: Positive = 1212.0
    mu: Positive = 380.0
    ma: Positive = 282.0
    axs: Positive = 1.753
    EIa: Positive = 12.5e6
    axle_half_length: Positive = 0.95
    ks: Positive = 2.5e6
    zeta_s: DampingRatio = 0.2
    kss: Positive = 2.4e6
    zeta_ss: DampingRatio = 0.2
    pss: Positive = 2.1
    sss: Positive = 2.1
    I_pitch: Positive | None = None
    I_roll: Positive | None = None
    J_axle: Positive | None = None
    I_body_roll: Positive | None = None

    def __post_init__(self) -> None:
        check_fields(self, "vehicle")  # types and ranges as declared above (trackaccel.schema)
        if self.I_pitch is None:
            object.__setattr__(self, "I_pitch", self.mb * self.axs**2 / 12)
        if self.I_roll is None:
            object.__setattr__(self, "I_roll", self.mb * self.pss**2 / 12)
        if self.J_axle is None:
            object.__setattr__(self, "J_axle", self.ma * self.axle_half_length**2 / 12)
        if self.I_body_roll is None:
            object.__setattr__(self, "I_body_roll", self.mv * self.sss**2 / 12)

    @property
    def c_primary(self) -> float:
        """Primary damping per wheel [N s/m] (TRCRV033: ``0.2*2*sqrt(ks*mb/2)``)."""
        return self.zeta_s * 2.0 * math.sqrt(self.ks * self.mb / 2)

    @property
    def c_secondary(self) -> float:
        """Secondary damping per side [N s/m] (TRCRV033: ``0.2*2*sqrt(kss*mv/2)``)."""
        return self.zeta_ss * 2.0 * math.sqrt(self.kss * self.mv / 2)

    @property
    def total_mass(self) -> float:
        """Mass carried by the four wheels [kg] (half body + bogie/sideframes + wheelsets)."""
        nb = 2 if self.kind == "three_piece" else 1
        return self.mv + nb * self.mb + 2 * (2 * self.mu + self.ma)

    @property
    def axle_load_t(self) -> float:
        """Static axle load [t]."""
        return self.total_mass / 2 / 1000.0


@dataclass(frozen=True)
class ContactParams:
    """Hertzian wheel/rail contact (thesis section 3.4, Lyons' method).

    Attributes
    ----------
    R1 : float [m]
        Wheel rolling radius (0.48, section 3.4; TRCRV033 uses 0.505).
    R1_tyre : float [m]
        Transverse tyre radius (``inf`` for a 1 in 20 coned wheel; -0.7 for a worn wheel).
    R2 : float [m]
        Rail head transverse radius (0.30).
    phi_deg : float [deg]
        Angle between the planes of the principal curvatures (90).
    E : float [Pa]
        Young's modulus of wheel and rail steel (2.1e11).
    nu : float [-]
        Poisson's ratio (0.3).
    """

    R1: Positive = 0.48
    R1_tyre: Annotated[float, ALLOW_INF] = math.inf
    R2: Positive = 0.30
    phi_deg: Annotated[float, Meta(ge=0, le=180)] = 90.0
    E: Positive = 2.1e11
    nu: Annotated[float, Meta(ge=0, le=0.4999)] = 0.3

    def __post_init__(self) -> None:
        check_fields(self, "contact")  # types and ranges as declared above (trackaccel.schema)
        if self.R1_tyre == 0:
            raise FieldError("contact.R1_tyre", f"must be a non-zero number or inf, got {self.R1_tyre!r}",
                             reason="range", value=self.R1_tyre)


Direction = Literal["forward", "reverse"]


@dataclass(frozen=True)
class RunParams:
    """What to run: speed, start and end positions, direction, frozen body state.

    Positions are of the TRAILING axle, in bays from the left end of the model (listing
    TRCRV033: ``T0 = 1*rl/vel``, ``Tf = 18*rl/vel``); the leading axle is ``axs`` ahead.

    Attributes
    ----------
    speed_kmh : float [km/h]
        Vehicle speed.
    start_bay, end_bay : float [bays]
        Trailing-axle position at start and end of the run.
    direction : {"forward", "reverse"}
        ``forward`` travels left to right over the defect as given; ``reverse`` runs the other way
        (implemented by mirroring the defect profile about the model's centre, so the same
        track positions are used: the vehicle always enters at the left).
    body_height_factor : float [-]
        Frozen body height as a fraction of its static deflection (thesis: 0.5-1.5; 1 = static).
    body_roll : float [rad]
        Frozen body roll angle (rail A side down is negative).
    """

    speed_kmh: Annotated[float, Meta(gt=0, le=600)] = 110.0
    start_bay: NonNegative = 1.0
    end_bay: Positive = 18.0
    direction: Direction = "forward"
    body_height_factor: Annotated[float, Meta(ge=0, le=5)] = 1.0
    body_roll: Annotated[float, Meta(ge=-0.2, le=0.2)] = 0.0

    def __post_init__(self) -> None:
        check_fields(self, "run")  # types and ranges as declared above (trackaccel.schema)
        if self.end_bay <= self.start_bay:
            raise FieldError("run.end_bay", f"must exceed start_bay ({self.start_bay}), got {self.end_bay}",
                             reason="range", value=self.end_bay)

    @property
    def speed(self) -> float:
        """Speed [m/s]."""
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class DefectParams:
    """Which rail surface defect to run (see :mod:`trackaccel.model.defects`).

    Attributes
    ----------
    name : str
        ``none``, ``corrugation``, ``site1``, ``site2``, ``site4`` or a path to a defect CSV.
    rail : {"A", "B", "both"}
        Rail (wheel path) carrying the profile (the listing: rail A only).
    centre_bay : float [bays]
        Position of the profile's origin from the left end (listing: ``12.2*rl``).
    scale : float [-]
        Depth multiplier (Fig 5.3: 0, 1/2, 1).
    depth : float [m]
        Corrugation half depth (amplitude; TRCRV033 ``del=0.000115``).
    wavelength : float [m]
        Corrugation wavelength (TRCRV033 ``lam=0.06``).
    profile : tuple of (rail, x_m, depth_m), optional
        The points of the profile CSV that ``name`` names, read at the edge
        (:func:`trackaccel.io.defects.with_defect_file`; parameter files and the CLI do it), so the
        model reads no file and the parameters carry the profile itself. Ignored for the built-in
        names; cleared by :func:`from_dict` when a file gives a new ``name`` without one.
    """

    name: NonBlankText = "none"
    rail: Literal["A", "B", "both"] = "A"
    centre_bay: NonNegative = 12.2
    scale: Annotated[float, Meta(ge=-100, le=100)] = 1.0
    depth: Annotated[float, Meta(ge=0, le=0.05)] = 0.000115
    wavelength: Positive = 0.06
    profile: Annotated[tuple[ProfilePoint, ...], Meta(min_length=1)] | None = None

    def __post_init__(self) -> None:
        check_fields(self, "defect")  # types and ranges as declared above (trackaccel.schema)


@dataclass(frozen=True)
class ModelParams:
    """Everything one simulation needs."""

    track: TrackParams = field(default_factory=TrackParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    contact: ContactParams = field(default_factory=ContactParams)
    run: RunParams = field(default_factory=RunParams)
    defect: DefectParams = field(default_factory=DefectParams)

    def __post_init__(self) -> None:
        for name, cls in (("track", TrackParams), ("vehicle", VehicleParams), ("contact", ContactParams),
                          ("run", RunParams), ("defect", DefectParams)):
            if not isinstance(getattr(self, name), cls):
                raise FieldError(name, f"must be a {cls.__name__}, got {type(getattr(self, name)).__name__}",
                                 reason="type", value=getattr(self, name))
        lead_end = self.run.end_bay * self.track.spacing + self.vehicle.axs
        if lead_end >= self.track.length:
            raise FieldError(
                "run.end_bay", f"leading axle would leave the model ({lead_end:.3f} m >= "
                f"{self.track.length:.3f} m); lower end_bay or add sleepers", reason="range", value=self.run.end_bay)

    def replace(self, **sections: Any) -> ModelParams:
        """Copy with whole sections or ``section__field=value`` overrides replaced."""
        cur = {f.name: getattr(self, f.name) for f in fields(self)}
        for key, val in sections.items():
            if "__" in key:
                sec, fname = key.split("__", 1)
                upd = {fname: val}
                if sec == "defect" and fname == "name" and "defect__profile" not in sections:
                    upd["profile"] = None  # a new defect name: the old file's points do not belong to it
                cur[sec] = dataclasses.replace(cur[sec], **upd)
            else:
                cur[key] = val
        return ModelParams(**cur)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


# ---------------------------------------------------------------------------------------------
# plain dicts (the TOML files: trackaccel.io.params)
# ---------------------------------------------------------------------------------------------

SECTIONS: dict[str, type] = {"track": TrackParams, "vehicle": VehicleParams, "contact": ContactParams,
             "run": RunParams, "defect": DefectParams}


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def to_dict(params: ModelParams) -> dict[str, dict[str, Any]]:
    """Plain nested dict (TOML/JSON-safe; ``inf`` as the string "inf")."""
    out: dict[str, dict[str, Any]] = {}
    for sec in SECTIONS:
        obj = getattr(params, sec)
        out[sec] = {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)
                    if getattr(obj, f.name) is not None}
    return out


