"""Three-axis magnetometer (MATH_SPEC §1.5, §7.2).

    m_m = R^T (m_0 + m_dist(p)) + b_hi + n_m          (tesla, body frame FRD)

``m_0`` is the site's field in NED from its total intensity F, inclination I (positive down) and
declination D (east of true north): ``m_0 = F [cos I cos D, cos I sin D, sin I]``. ``b_hi`` is the
residual hard-iron offset (body frame, constant). ``m_dist`` is an optional local disturbance: a
constant extra field (NED) inside axis-aligned boxes, e.g. near steel structures or power cables.

Default values:
  * site: Zarqa, Jordan (the paper's Hashemite University campus): F ≈ 44.5 µT, I ≈ 47°, D ≈ 4.5° E,
    rounded values of the World Magnetic Model for 2022 (approximate; set your own site).
  * noise 0.3 µT per axis (1σ) at 50 Hz, the order of the HMC5883L / IST8310 compasses on Pixhawk
    GPS masts (HMC5883L: 2 mG ≈ 0.2 µT resolution at its default gain).
  * residual hard-iron offset after calibration: (0.2, −0.1, 0.15) µT.
Parameters are given in µT (names end in ``_ut``); the kernel works and outputs in tesla.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import XYZ, Layout, pack
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.sensors.imu import check_vector, rot_t_vec, sample_decimation, validate_fields

MAX_REGIONS = 8
"""Most disturbance boxes a magnetometer can hold."""

UT = 1e-6  # tesla per microtesla

# ---- parameter array layout ------------------------------------------------------------------
# one disturbance box: the box, then the field added inside it
REGION = Layout("magnetometer_region", box=("x_min", "x_max", "y_min", "y_max", "z_min", "z_max"), field=XYZ)  # T
PARAMS = Layout(
    "magnetometer_params",
    rate_hz=1,
    field_ned=XYZ,  # m_0 (T)
    noise=1,  # T, 1σ per axis per sample
    hard_iron=XYZ,  # body-frame offset (T)
    n_regions=1,
    regions=MAX_REGIONS * REGION.size,
)

# ---- state --------------------------------------------------------------------------------------
STATE = Layout(
    "magnetometer_state",
    decim=1,
)

# ---- output -------------------------------------------------------------------------------------
OUT = Layout(
    "magnetometer_out",
    new=1,
    t=1,
    field=3,  # 3: m_m (T, body)
)


def field_ned(strength_ut: float, inclination_deg: float, declination_deg: float) -> np.ndarray:
    """The Earth field in NED (tesla) from intensity (µT), inclination and declination (deg)."""
    inc = math.radians(inclination_deg)
    dec = math.radians(declination_deg)
    return strength_ut * UT * np.array(
        [math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)]
    )


@dataclass
class MagDisturbance:
    """A local field disturbance: ``field_ut`` (NED, µT) added inside an axis-aligned NED box (m)."""

    box: tuple  # (x_min, x_max, y_min, y_max, z_min, z_max), m, NED
    field_ut: tuple  # (N, E, D), µT

    def __post_init__(self):
        self.box = check_vector("magnetometer.disturbances.box", self.box, 6)
        self.field_ut = check_vector("magnetometer.disturbances.field_ut", self.field_ut, 3)
        b = self.box
        if not (b[0] < b[1] and b[2] < b[3] and b[4] < b[5]):
            raise UserError("magnetometer.disturbances.box: need x_min < x_max, y_min < y_max, z_min < z_max")


@dataclass
class MagnetometerParams:
    """Magnetometer parameters; field values in µT, angles in degrees (defaults: see module)."""

    rate_hz: float = 50.0
    strength_ut: float = 44.5
    inclination_deg: float = 47.0
    declination_deg: float = 4.5
    noise_ut: float = 0.3
    hard_iron_ut: tuple = (0.2, -0.1, 0.15)
    disturbances: list = field(default_factory=list)  # list of MagDisturbance (or dicts)

    def __post_init__(self):
        validate_fields(
            self,
            "magnetometer",
            vector_fields=("hard_iron_ut",),
            zero_ok=("noise_ut",),
            signed=("inclination_deg", "declination_deg"),
        )
        if not -90.0 <= self.inclination_deg <= 90.0:
            raise UserError(f"magnetometer.inclination_deg: must be in [-90, 90], got {self.inclination_deg}")
        if not -180.0 <= self.declination_deg <= 180.0:
            raise UserError(f"magnetometer.declination_deg: must be in [-180, 180], got {self.declination_deg}")
        regions = [d if isinstance(d, MagDisturbance) else MagDisturbance(**d) for d in self.disturbances]
        if len(regions) > MAX_REGIONS:
            raise UserError(f"magnetometer.disturbances: at most {MAX_REGIONS} regions, got {len(regions)}")
        self.disturbances = regions

    @property
    def field_ned(self) -> np.ndarray:
        """The site's field m_0 in NED (tesla)."""
        return field_ned(self.strength_ut, self.inclination_deg, self.declination_deg)

    def to_array(self) -> np.ndarray:
        regions = np.zeros((MAX_REGIONS, REGION.size))
        for k, d in enumerate(self.disturbances):
            regions[k, REGION.box:REGION.box + 6] = d.box
            regions[k, REGION.field:REGION.field + 3] = np.array(d.field_ut) * UT
        return pack(PARAMS, self, noise=self.noise_ut * UT, hard_iron=np.array(self.hard_iron_ut) * UT,
                    n_regions=len(self.disturbances), regions=regions)


@njit
def mag_init(prm, state, decimation):
    state[STATE.decim] = decimation


@njit
def mag_world_field(prm, p):
    """Field in NED (T) at NED position ``p`` (m): the Earth field plus any disturbance box (a 3-tuple)."""
    m0 = prm[PARAMS.field_ned]
    m1 = prm[PARAMS.field_ned + 1]
    m2 = prm[PARAMS.field_ned + 2]
    for k in range(int(prm[PARAMS.n_regions])):
        base = PARAMS.regions + k * REGION.size
        inside = True
        for axis in range(3):
            if p[axis] < prm[base + REGION.box + 2 * axis] or p[axis] > prm[base + REGION.box + 2 * axis + 1]:
                inside = False
        if inside:
            m0 += prm[base + REGION.field]
            m1 += prm[base + REGION.field + 1]
            m2 += prm[base + REGION.field + 2]
    return (m0, m1, m2)


@njit
def mag_step(prm, state, rng, step, t, q, p, out):
    """Called every physics step with the true attitude ``q`` (body-to-world) and NED position
    ``p`` (m). On a sample step writes m_m (T, body) and out[OUT.new] = 1, else out[OUT.new] = 0."""
    if step % int(state[STATE.decim]) != 0:
        out[OUT.new] = 0.0
        return
    m_body = rot_t_vec(q, mag_world_field(prm, p))
    for i in range(3):
        out[OUT.field + i] = m_body[i] + prm[PARAMS.hard_iron + i] + prm[PARAMS.noise] * normal(rng)
    out[OUT.t] = t
    out[OUT.new] = 1.0


class Magnetometer:
    """A seeded magnetometer (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: MagnetometerParams, physics_rate_hz: float, seed: int = 0, name: str = "mag"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "magnetometer.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(STATE.size)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(OUT.size)
        mag_init(self.prm, self.state, float(self.decimation))

    def step(self, step: int, t: float, q, p) -> bool:
        mag_step(self.prm, self.state, self.rng, step, t, np.asarray(q, float), np.asarray(p, float), self.out)
        return self.out[OUT.new] > 0.5

    @property
    def field(self) -> np.ndarray:
        return self.out[OUT.field : OUT.field + 3].copy()
