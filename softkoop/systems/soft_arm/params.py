"""Physical parameters of the simulated pneumatic soft arm and the three thesis presets.

The arm hangs from a fixed base along ``-z``. It is made of ``n_sections`` bending sections, each a
chain of ``links_per_section`` short capsules joined by spring-damper joints (two bending hinges and
one axial slide). Each section carries three pneumatic artificial muscles (PAMs, McKibben actuators)
modelled as spatial tendons at 120 degrees around the cross-section.

Stiffness and damping are given per *section* (moment per unit total bending angle of one section,
force per unit axial compression of one section) so that the values do not depend on the
discretization; the model builder converts them to per-joint values (springs in series).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

from ..._validation import check_int, check_positive

__all__ = ["SoftArmParams", "PRESETS", "OUTPUT_KINDS"]

#: The output maps a preset can use: laser dot on a board (2), tip position + velocity (6),
#: end positions of every section (3 * n_sections).
OUTPUT_KINDS = ("laser", "tip6", "ends")


@dataclass(frozen=True)
class SoftArmParams:
    """Parameters of :class:`softkoop.systems.SoftArm` (SI units).

    Parameters
    ----------
    n_sections : int
        Number of bending sections (each with three PAMs).
    links_per_section : int
        Rigid links per section (discretization; more is smoother and slower).
    section_length : float
        Length of one section in m.
    radius : float
        Outer radius of the foam body in m (visual/inertia only).
    tendon_offset : float
        Distance of each PAM from the arm's centre line in m (the moment arm).
    section_mass : float
        Mass of one section in kg, spread evenly over its links.
    tip_mass : float
        Fixed end-effector mass in kg (laser pointer, gripper).
    payload : float
        Default payload at the tip in kg (added to ``tip_mass``; also settable at reset).
    bend_stiffness : float
        Bending stiffness of one section in N·m/rad (moment per unit total bend angle, EI/L).
    bend_damping : float
        Bending damping of one section in N·m·s/rad.
    stiffness_scale : tuple of float
        Per-section factors on ``bend_stiffness`` (empty: all 1), e.g. a stiffer
        lower section of the laser arm so that the tip keeps pointing down.
    axial_stiffness : float
        Axial stiffness of one section in N/m.
    axial_damping : float
        Axial damping of one section in N·s/m.
    max_force : float
        Blocked (isometric, un-contracted) PAM force at a 10 V command in N.
    strain_zero_force : float
        Contraction ratio (shortening / rest length) at which the PAM force has fallen to zero; the
        force falls linearly with contraction between 0 and this value. The tangent at rest of the
        McKibben law F ~ 3 (1 - eps)^2 cos^2(b0) - 1 gives (3 cos^2 b0 - 1) / (6 cos^2 b0), 0.18 for
        a braid angle b0 of about 44 degrees.
    pressure_max : float
        Pressure at a 10 V command in Pa (for reporting :meth:`SoftArm.pressure`).
    lag : float
        Time constant of the first-order pressure-regulator lag in s.
    antagonistic : bool
        Laser-arm wiring: with two sections, pressure line i also drives the PAM of the second section
        on the opposite side, so the lower section bends against the upper one and the tip keeps
        pointing down (thesis Ch. 4.3.1). Requires ``n_sections == 2``.
    output : str
        ``"laser"`` (2-D laser-dot position on the board, m), ``"tip6"`` (tip position in m and
        velocity in m/s, eq. 3.64) or ``"ends"`` (end positions of all sections, m).
    board_distance : float
        Distance of the board below the relaxed tip in m (laser output).
    Ts : float
        Sampling period in s.
    timestep : float
        Largest physics time step in s; the plant uses ``Ts / ceil(Ts / timestep)``.
    noise_std : float
        Standard deviation of the white measurement noise on positions in m.
    velocity_noise_std : float
        Standard deviation of the white measurement noise on velocities in m/s.
    disturbance_std : float
        Stationary standard deviation of a slowly varying (Ornstein-Uhlenbeck) pressure-regulator
        error added to each pressure line's command, in V.
    disturbance_time : float
        Correlation time of that regulator error in s.
    gravity : float
        Gravitational acceleration in m/s^2.
    """

    n_sections: int = 1
    links_per_section: int = 8
    section_length: float = 0.30
    radius: float = 0.02
    tendon_offset: float = 0.015
    section_mass: float = 0.15
    tip_mass: float = 0.03
    payload: float = 0.0
    bend_stiffness: float = 0.35
    bend_damping: float = 0.08
    stiffness_scale: tuple = ()
    axial_stiffness: float = 3000.0
    axial_damping: float = 30.0
    max_force: float = 30.0
    strain_zero_force: float = 0.25
    pressure_max: float = 140e3
    lag: float = 0.2
    antagonistic: bool = False
    output: str = "tip6"
    board_distance: float = 0.34
    Ts: float = 0.02
    timestep: float = 0.004
    noise_std: float = 0.0
    velocity_noise_std: float = 0.0
    disturbance_std: float = 0.0
    disturbance_time: float = 1.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        check_int("n_sections", self.n_sections, 1)
        check_int("links_per_section", self.links_per_section, 2)
        for name in ("section_length", "radius", "tendon_offset", "section_mass", "bend_stiffness",
                     "bend_damping", "axial_stiffness", "axial_damping", "max_force", "pressure_max",
                     "lag", "board_distance", "Ts", "timestep", "disturbance_time"):
            check_positive(name, getattr(self, name))
        for name in ("tip_mass", "payload", "noise_std", "velocity_noise_std", "disturbance_std", "gravity"):
            check_positive(name, getattr(self, name), strict=False)
        if not 0.0 < float(self.strain_zero_force) < 1.0:
            raise ValueError(f"strain_zero_force: expected a contraction ratio in (0, 1), "
                             f"received {self.strain_zero_force!r}")
        scale = tuple(float(v) for v in self.stiffness_scale)
        if scale and (len(scale) != self.n_sections or not all(v > 0 and v < float("inf") for v in scale)):
            raise ValueError(f"stiffness_scale: expected {self.n_sections} positive factors or (), "
                             f"received {self.stiffness_scale!r}")
        object.__setattr__(self, "stiffness_scale", scale)
        if self.output not in OUTPUT_KINDS:
            raise ValueError(f"output: expected one of {OUTPUT_KINDS}, received {self.output!r}")
        if self.antagonistic and self.n_sections != 2:
            raise ValueError(f"antagonistic: the laser-arm wiring needs n_sections == 2, "
                             f"received n_sections={self.n_sections}")
        if self.timestep > self.Ts:
            raise ValueError(f"timestep: expected at most Ts={self.Ts} s, received {self.timestep}")

    # ----------------------------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        """Number of pressure lines (3 per section, or 3 for the antagonistic laser arm)."""
        return 3 if self.antagonistic else 3 * self.n_sections

    @property
    def n_outputs(self) -> int:
        """Output dimension."""
        return {"laser": 2, "tip6": 6, "ends": 3 * self.n_sections}[self.output]

    def section_scale(self, s: int) -> float:
        """Bending-stiffness factor of section ``s``."""
        return self.stiffness_scale[s] if self.stiffness_scale else 1.0

    @property
    def length(self) -> float:
        """Total arm length in m."""
        return self.n_sections * self.section_length

    def with_(self, **changes) -> "SoftArmParams":
        """A copy with some fields changed (validated again)."""
        names = {f.name for f in fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise TypeError(f"changes: unknown SoftArmParams fields {bad}")
        return replace(self, **changes)

    # ----------------------------------------------------------------------------------------
    @classmethod
    def laser(cls) -> "SoftArmParams":
        """The Ch. 4.3 laser-pointer arm: two antagonistic sections on three lines, laser-dot output.

        Board 0.34 m below the relaxed tip, Ts = 0.083 s, 0-10 V for about 0-140 kPa. The regulator
        error and camera noise are calibrated so that repeated periods of the sinusoids (4.13)
        scatter about their mean with a standard deviation near the 0.215 cm of Fig. 4.4.
        """
        return cls(n_sections=2, links_per_section=5, section_length=0.25, radius=0.025,
                   tendon_offset=0.016, section_mass=0.10, tip_mass=0.05, bend_stiffness=0.12,
                   bend_damping=0.15, stiffness_scale=(1.0, 3.5), axial_stiffness=3000.0,
                   axial_damping=20.0, max_force=28.0,
                   strain_zero_force=0.18, pressure_max=140e3, lag=0.2, antagonistic=True,
                   output="laser", board_distance=0.34, Ts=0.083, timestep=0.004,
                   noise_std=0.001, disturbance_std=0.12, disturbance_time=1.5)

    @classmethod
    def tip6(cls) -> "SoftArmParams":
        """The Ch. 3.3 arm: one section of three PAMs; tip position and velocity (3.64), Ts = 0.02 s."""
        return cls(n_sections=1, links_per_section=8, section_length=0.30, radius=0.02,
                   tendon_offset=0.018, section_mass=0.15, tip_mass=0.03, bend_stiffness=0.12,
                   bend_damping=0.03, axial_stiffness=3000.0, axial_damping=30.0, max_force=30.0,
                   strain_zero_force=0.18, pressure_max=140e3, lag=0.2, output="tip6", Ts=0.02,
                   timestep=0.004, noise_std=0.001, velocity_noise_std=0.005, disturbance_std=0.05,
                   disturbance_time=1.0)

    @classmethod
    def manipulator(cls) -> "SoftArmParams":
        """The Ch. 5.3 manipulator: 0.7 m, three sections, nine PAMs (0-275 kPa), section ends as output.

        Ts = 0.083 s (12 Hz, as in the thesis's control and load-estimation experiments); payload
        0-0.3 kg at the gripper. The regulator error is calibrated so that under 10 s sinusoids the
        end effector strays from its mean period by about 9.5 mm on average (Ch. 5.3.1: 9.45 mm).
        Physics step 6 ms (laser, tip6: 4 ms): outputs within 0.4 mm of a 0.5 ms integration.
        """
        return cls(n_sections=3, links_per_section=4, section_length=0.7 / 3, radius=0.03,
                   tendon_offset=0.02, section_mass=0.15, tip_mass=0.10, bend_stiffness=1.2,
                   bend_damping=0.6, axial_stiffness=6000.0, axial_damping=40.0, max_force=60.0,
                   strain_zero_force=0.18, pressure_max=275e3, lag=0.2, output="ends", Ts=0.083,
                   timestep=0.006, noise_std=0.002, disturbance_std=0.4, disturbance_time=1.0)


#: Preset name -> constructor of its parameters.
PRESETS = {"laser": SoftArmParams.laser, "tip6": SoftArmParams.tip6,
           "manipulator": SoftArmParams.manipulator}
