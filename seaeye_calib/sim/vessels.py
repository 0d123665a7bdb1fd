"""Vessels as 3-D solids from real ship dimensions, and their AIS identity.

A vessel is a small set of convex prisms in its own frame (x forward, y starboard, z up, metres;
origin = the hull centre at the waterline: halfway between stern and stem, on the centreline): the
hull (a convex waterline polygon — transom, parallel midbody, elliptic bow — extruded to the
freeboard), and superstructure, funnel, mast, container stacks or cargo cranes above the deck. The
hull's plan polygon at z = 0 is the waterline contour that the sea cuts. Dimensions follow the
ship type (length 12–300 m; beam, freeboard and superstructure heights in proportion, from typical
ships of each type).

AIS: dimensions to bow / stern / port / starboard (A, B, C, D) are integers in metres with A + B the
length and C + D the beam, measured from the GNSS antenna, so the antenna sits at
x = L/2 − A, y = C − B_beam/2 in the vessel frame — exactly as the static message says.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# kind: length range (m), beam/length, freeboard range (m), AIS ship type, speed range (kn),
#       AIS class ("A", "B" or "AB": either), relative frequency
KINDS: dict[str, dict] = {
    "pleasure": dict(length=(12, 25), beam=0.32, freeboard=(1.0, 1.6), ship_type=37, speed=(5, 18), ais="B"),
    "fishing": dict(length=(18, 40), beam=0.28, freeboard=(1.8, 3.0), ship_type=30, speed=(6, 11), ais="AB"),
    "tug": dict(length=(25, 40), beam=0.34, freeboard=(2.0, 3.0), ship_type=52, speed=(8, 12), ais="A"),
    "coaster": dict(length=(60, 100), beam=0.16, freeboard=(3.5, 6.0), ship_type=70, speed=(9, 13), ais="A"),
    "cargo": dict(length=(100, 190), beam=0.155, freeboard=(5.0, 9.0), ship_type=70, speed=(11, 15), ais="A"),
    "tanker": dict(length=(150, 300), beam=0.18, freeboard=(5.0, 12.0), ship_type=80, speed=(11, 15), ais="A"),
    "container": dict(length=(180, 300), beam=0.14, freeboard=(8.0, 12.0), ship_type=71, speed=(14, 21), ais="A"),
    "ferry": dict(length=(130, 220), beam=0.15, freeboard=(10.0, 14.0), ship_type=60, speed=(17, 24), ais="A"),
}
SMALL_KINDS = ("pleasure", "fishing", "tug")
LARGE_KINDS = ("tanker", "container", "ferry")

_HULL_COLOURS = [(0.025, 0.025, 0.03), (0.02, 0.03, 0.08), (0.16, 0.035, 0.025), (0.03, 0.07, 0.04),
                 (0.10, 0.10, 0.11), (0.06, 0.03, 0.02)]
_WHITE = [(0.72, 0.72, 0.70), (0.66, 0.64, 0.56), (0.60, 0.62, 0.64)]
_FUNNEL = [(0.5, 0.06, 0.04), (0.05, 0.07, 0.3), (0.55, 0.45, 0.1), (0.05, 0.05, 0.05), (0.6, 0.6, 0.6)]
_BOX = [(0.45, 0.08, 0.05), (0.08, 0.2, 0.4), (0.35, 0.35, 0.35), (0.1, 0.3, 0.12), (0.55, 0.4, 0.1),
        (0.6, 0.6, 0.58), (0.3, 0.12, 0.3)]
_MIDS = (230, 265, 266, 276, 273, 211, 219, 257, 636, 538, 209, 244, 255, 248)
_WORDS_A = ("NORDIC", "BALTIC", "POLAR", "SEA", "ARCTIC", "FINN", "SILVER", "NORTHERN", "AMBER", "ISLAND",
            "STELLA", "VIKING", "CORAL", "OCEAN", "BOTNIA", "GOTLAND")
_WORDS_B = ("STAR", "QUEEN", "TRADER", "SPIRIT", "EXPRESS", "WIND", "PEARL", "CARRIER", "LINK", "PRIDE",
            "HAWK", "WAVE", "FORTUNA", "MARINER", "BREEZE", "GLORY")


@dataclass(frozen=True)
class Part:
    """A convex prism of a vessel: plan polygon (n, 2) of (x fwd, y stbd) metres, from z0 to z1 (m up)."""

    name: str
    plan: np.ndarray
    z0: float
    z1: float
    albedo: tuple[float, float, float]


@dataclass
class Vessel:
    """A vessel's static description (placement and track are added by ``fleet``)."""

    vessel_id: int
    kind: str
    length_m: int
    beam_m: int
    freeboard_m: float
    parts: list[Part]
    ship_type: int
    has_ais: bool
    ais_class: str | None  # "A", "B" or None
    mmsi: int | None
    name: str
    callsign: str
    imo: int
    to_bow: int
    to_stern: int
    to_port: int
    to_starboard: int
    gps_rms_m: float
    draught_m: float
    extra: dict = field(default_factory=dict)

    @property
    def waterline(self) -> np.ndarray:
        """The hull's waterline contour: convex polygon (n, 2), (x fwd, y stbd) metres."""
        return self.parts[0].plan

    @property
    def antenna_xy_m(self) -> tuple[float, float]:
        """GNSS antenna position (fwd, stbd) from the hull centre, as the AIS dimensions state."""
        return self.length_m / 2.0 - self.to_bow, self.to_port - self.beam_m / 2.0

    @property
    def air_draft_m(self) -> float:
        return max(p.z1 for p in self.parts)


def hull_plan(length: float, beam: float, bow_fraction: float, n_bow: int = 8) -> np.ndarray:
    """Convex waterline polygon: transom, chamfered stern, parallel midbody, elliptic bow.

    Vertices run stern port → stern starboard → along the starboard side to the stem → back along
    the port side; the polygon is convex and contains the origin.
    """
    L2, B2 = length / 2.0, beam / 2.0
    lb = bow_fraction * length
    xf = L2 - lb
    th = np.linspace(0.0, np.pi / 2, n_bow + 1)
    stbd = [(xf + lb * np.sin(t), B2 * np.cos(t)) for t in th]  # shoulder → stem
    port = [(x, -y) for x, y in reversed(stbd[:-1])]  # stem excluded (shared)
    xs = -L2 + 0.05 * length
    pts = [(-L2, -0.40 * beam), (-L2, 0.40 * beam), (xs, B2)] + stbd + port + [(xs, -B2)]
    return np.asarray(pts, float)


def _box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def _clip_plan_x(plan: np.ndarray, x_min: float) -> np.ndarray:
    """Part of a convex plan polygon with x ≥ x_min (Sutherland–Hodgman against one line)."""
    out = []
    n = len(plan)
    for i in range(n):
        a, b = plan[i], plan[(i + 1) % n]
        ia, ib = a[0] >= x_min, b[0] >= x_min
        if ia:
            out.append(a)
        if ia != ib:
            t = (x_min - a[0]) / (b[0] - a[0])
            out.append(a + t * (b - a))
    return np.asarray(out, float)


def build_parts(kind: str, L: float, B: float, F: float, rng: np.random.Generator) -> list[Part]:
    """The convex parts of a vessel of ``kind`` with length L, beam B and freeboard F (metres)."""
    hull_col = _HULL_COLOURS[rng.integers(len(_HULL_COLOURS))]
    white = _WHITE[rng.integers(len(_WHITE))]
    funnel = _FUNNEL[rng.integers(len(_FUNNEL))]
    bow = {"pleasure": 0.45, "fishing": 0.4, "tug": 0.4, "ferry": 0.3}.get(kind, 0.22)
    if kind == "pleasure":
        hull_col = white
    plan = hull_plan(L, B, bow)
    parts = [Part("hull", plan, 0.0, F, hull_col)]
    u = lambda a, b: float(rng.uniform(a, b))
    L2, B2 = L / 2, B / 2
    if kind == "pleasure":
        parts.append(Part("cabin", _box(-0.25 * L, 0.1 * L, -0.35 * B, 0.35 * B), F, F + u(1.2, 2.0), white))
    elif kind in ("fishing", "tug"):
        xh = u(0.0, 0.2) * L if kind == "fishing" else u(-0.05, 0.1) * L
        hh = u(3.0, 4.0) if kind == "fishing" else u(4.5, 6.5)
        parts.append(Part("wheelhouse", _box(xh - 0.12 * L, xh + 0.12 * L, -0.35 * B, 0.35 * B), F, F + hh, white))
        parts.append(Part("mast", _box(xh - 0.3, xh + 0.3, -0.3, 0.3), F + hh, F + hh + u(3.0, 6.0), (0.3, 0.3, 0.3)))
        if kind == "tug":
            parts.append(Part("funnel", _box(xh - 0.25 * L, xh - 0.15 * L, -0.15 * B, 0.15 * B), F, F + hh + 1.0, funnel))
    elif kind in ("coaster", "cargo", "tanker"):
        hh = {"coaster": u(8, 11), "cargo": u(12, 17), "tanker": u(15, 20)}[kind]
        x0 = -L2 + 0.06 * L
        x1 = -L2 + u(0.14, 0.2) * L
        parts.append(Part("house", _box(x0, x1, -0.45 * B, 0.45 * B), F, F + hh, white))
        parts.append(Part("wheelhouse", _box(x1 - 0.5 * (x1 - x0), x1, -B2, B2), F + hh, F + hh + 2.5, white))
        parts.append(Part("funnel", _box(x0 - 0.02 * L, x0 + 0.04 * L, -0.12 * B, 0.12 * B), F + hh * 0.6,
                          F + hh + 4.0, funnel))
        parts.append(Part("forecastle", _clip_plan_x(plan, L2 - 0.1 * L), F, F + 2.0, hull_col))
        if kind == "cargo":
            for xc in np.linspace(-0.15 * L, 0.3 * L, 3):
                parts.append(Part("crane", _box(xc - 0.7, xc + 0.7, -0.7, 0.7), F, F + u(14, 20), funnel))
        if kind == "tanker":
            parts.append(Part("pipes", _box(-L2 + 0.22 * L, L2 - 0.12 * L, -0.15 * B, 0.15 * B), F, F + 1.5,
                              (0.35, 0.35, 0.33)))
    elif kind == "container":
        hh = u(24, 30)
        xh = -L2 + u(0.2, 0.3) * L
        parts.append(Part("house", _box(xh - 0.03 * L, xh + 0.03 * L, -0.42 * B, 0.42 * B), F, F + hh, white))
        parts.append(Part("bridge", _box(xh - 0.02 * L, xh + 0.03 * L, -B2, B2), F + hh, F + hh + 2.5, white))
        parts.append(Part("funnel", _box(-L2 + 0.08 * L, -L2 + 0.12 * L, -0.12 * B, 0.12 * B), F, F + hh - 2.0, funnel))
        parts.append(Part("forecastle", _clip_plan_x(plan, L2 - 0.08 * L), F, F + 2.5, hull_col))
        hc = u(8, min(15, hh - 4))
        edges = np.concatenate([[-L2 + 0.13 * L], np.linspace(xh + 0.04 * L, L2 - 0.12 * L, 5)])
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            if a == edges[0]:
                b = xh - 0.035 * L
            col = _BOX[rng.integers(len(_BOX))]
            parts.append(Part("containers", _box(a + 1.0, b - 1.0, -0.46 * B, 0.46 * B), F, F + hc * u(0.7, 1.0), col))
    elif kind == "ferry":
        hs = u(12, 18)
        parts.append(Part("superstructure", _box(-L2 + 0.08 * L, L2 - 0.25 * L, -0.48 * B, 0.48 * B), F, F + hs, white))
        parts.append(Part("upper", _box(-L2 + 0.25 * L, L2 - 0.32 * L, -0.4 * B, 0.4 * B), F + hs, F + hs + u(4, 7), white))
        parts.append(Part("funnel", _box(-L2 + 0.2 * L, -L2 + 0.28 * L, -0.15 * B, 0.15 * B), F + hs,
                          F + hs + u(8, 11), funnel))
    return parts


def waterline_distance_m(plan: np.ndarray, direction_xy) -> float:
    """Distance from the origin to the boundary of a convex polygon containing it, along a direction.

    ``direction_xy`` is a unit vector (x fwd, y stbd). This is how far the near-side waterline lies
    in front of the hull centre along the line of sight.
    """
    d = np.asarray(direction_xy, float)
    best = np.inf
    n = len(plan)
    for i in range(n):
        a, b = plan[i], plan[(i + 1) % n]
        e = b - a
        den = d[0] * (-e[1]) - d[1] * (-e[0])  # solve t d = a + s e
        if abs(den) < 1e-15:
            continue
        t = (a[0] * (-e[1]) - a[1] * (-e[0])) / den
        s = (d[0] * a[1] - d[1] * a[0]) / den
        if t > 0 and -1e-12 <= s <= 1 + 1e-12:
            best = min(best, t)
    return float(best)


def _imo(rng) -> int:
    """A 7-digit IMO number with a valid check digit."""
    d = [int(x) for x in str(int(rng.integers(900000, 999999)))]
    check = sum(a * w for a, w in zip(d, (7, 6, 5, 4, 3, 2))) % 10
    return int("".join(map(str, d)) + str(check))


def make_vessel(vessel_id: int, kind: str, rng: np.random.Generator, *, has_ais: bool, used_mmsi: set,
                gps_rms_m: tuple[float, float]) -> Vessel:
    """Draw a vessel of ``kind`` (dimensions, parts, AIS identity and antenna position)."""
    k = KINDS[kind]
    L = int(round(rng.uniform(*k["length"])))
    B = max(3, int(round(L * k["beam"] * rng.uniform(0.9, 1.1))))
    F = float(rng.uniform(*k["freeboard"]))
    parts = build_parts(kind, L, B, F, rng)
    cls = None
    if has_ais:
        cls = k["ais"] if k["ais"] != "AB" else ("A" if rng.uniform() < 0.5 else "B")
    mmsi = None
    if has_ais:
        while True:
            mmsi = int(_MIDS[rng.integers(len(_MIDS))] * 1_000_000 + rng.integers(100000, 999999))
            if mmsi not in used_mmsi:
                used_mmsi.add(mmsi)
                break
    # GNSS antenna: on the bridge / wheelhouse roof of ships, on the stern arch of small craft
    house = next((p for p in parts if p.name in ("wheelhouse", "bridge", "upper", "house", "cabin")), None)
    if kind == "pleasure":
        x_ant = -0.35 * L
    elif house is not None:
        x_ant = float(house.plan[:, 0].mean())
    else:
        x_ant = 0.0
    y_ant = float(rng.uniform(-0.15, 0.15) * B)
    to_bow = int(np.clip(round(L / 2 - x_ant), 1, L - 1))
    to_port = int(np.clip(round(B / 2 + y_ant), 0, B))
    name = f"{_WORDS_A[rng.integers(len(_WORDS_A))]} {_WORDS_B[rng.integers(len(_WORDS_B))]}"
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    callsign = "".join(letters[i] for i in rng.integers(0, 26, size=2)) + str(int(rng.integers(1000, 9999)))
    return Vessel(vessel_id=vessel_id, kind=kind, length_m=L, beam_m=B, freeboard_m=F, parts=parts,
                  ship_type=k["ship_type"], has_ais=has_ais, ais_class=cls, mmsi=mmsi, name=name,
                  callsign=callsign, imo=_imo(rng), to_bow=to_bow, to_stern=L - to_bow, to_port=to_port,
                  to_starboard=B - to_port, gps_rms_m=float(rng.uniform(*gps_rms_m)),
                  draught_m=round(float(min(0.7 * F + 0.03 * L, 15.0)), 1))
