"""Built-in tracks, designed for this project from straights, clothoids and arcs.

Each layout is a list of pieces along which curvature is linear in arc length (a straight, a
clothoid transition or a constant-radius arc), so curvature is continuous everywhere. The
centre line is integrated from the curvature profile, sampled every 2 m and interpolated by
:meth:`Track.from_centerline`. Circuits are closed exactly: their corners turn by 360 degrees
in total and two designated straights get the lengths that bring the line back to its start
(a 2x2 linear system, since a straight's heading does not depend on its length).

- ``dart-gp`` (default): ~3.5 km race circuit, 12 m wide (6 + 6): a 900 m main straight, a
  hairpin (R = 17 m), a chicane (R = 35 m), fast sweepers (R = 150-300 m).
- ``dart-short``: ~1 km tight circuit, 10 m wide, corners of R = 20-40 m.
- ``dart-road``: ~1 km open two-lane road, reference = road centre, lanes 3.5 m
  (``width_left = width_right = 3.5``), starts with a 120 m straight, bends of R = 60-150 m.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import cumulative_simpson

from dartmpc.errors import TrackError
from dartmpc.track.track import Track

DEFAULT_TRACK = "dart-gp"


@dataclass(frozen=True)
class Piece:
    """Arc length ``length`` (m) with curvature linear from ``k0`` to ``k1`` (1/m)."""

    length: float
    k0: float = 0.0
    k1: float = 0.0
    free: bool = False     # length solved for to close the circuit

    def heading_change(self) -> float:
        """Total turn of the piece (rad)."""
        return 0.5 * (self.k0 + self.k1) * self.length


def straight(length: float, free: bool = False) -> list[Piece]:
    """A straight of ``length`` m (``free``: its length closes the circuit)."""
    return [Piece(length, free=free)]


def corner(radius: float, angle_deg: float, transition: float) -> list[Piece]:
    """Clothoid-arc-clothoid corner: turn ``angle_deg`` (> 0 left) at radius ``radius`` m.

    The clothoids are ``transition`` m long each; the arc is what remains of the turn.
    """
    k = np.sign(angle_deg) / radius
    arc = radius * np.radians(abs(angle_deg)) - transition
    if arc < 0:
        raise ValueError(f"corner R={radius} angle={angle_deg}: transition {transition} too long")
    return [Piece(transition, 0.0, k), Piece(arc, k, k), Piece(transition, k, 0.0)]


def _integrate(piece: Piece, psi0: float, step: float) -> tuple[np.ndarray, float]:
    """Points along ``piece`` from the origin at heading ``psi0`` (excluding the start)."""
    n = max(1, int(np.ceil(piece.length / step)))
    u = np.linspace(0.0, piece.length, 8 * n + 1)
    psi = psi0 + piece.k0 * u + 0.5 * (piece.k1 - piece.k0) / piece.length * u ** 2
    x = cumulative_simpson(np.cos(psi), x=u, initial=0.0)
    y = cumulative_simpson(np.sin(psi), x=u, initial=0.0)
    return np.c_[x, y][8::8], float(psi[-1])


def layout_points(pieces: list[Piece], closed: bool, step: float = 2.0) -> np.ndarray:
    """Centre-line points (m) every ~``step`` m; closed layouts end back at their start."""
    if closed:
        turn = sum(p.heading_change() for p in pieces)
        if abs(turn - 2 * np.pi) > 1e-9:
            raise ValueError(f"a circuit must turn by 360 deg, this one turns {np.degrees(turn)}")
        pieces = _close(pieces, step)
    pts, psi, origin = [np.zeros((1, 2))], 0.0, np.zeros(2)
    for piece in pieces:
        seg, psi = _integrate(piece, psi, step)
        pts.append(origin + seg)
        origin = origin + seg[-1]
    xy = np.vstack(pts)
    return xy[:-1] if closed else xy


def _close(pieces: list[Piece], step: float) -> list[Piece]:
    """Solve the two free straights' lengths so the layout ends at its start."""
    free = [i for i, p in enumerate(pieces) if p.free]
    if len(free) != 2:
        raise ValueError("a circuit needs exactly two free straights")
    end, psi, dirs = np.zeros(2), 0.0, {}
    for i, piece in enumerate(pieces):
        if piece.free:
            dirs[i] = np.array([np.cos(psi), np.sin(psi)])
            continue
        seg, psi = _integrate(piece, psi, step)
        end = end + seg[-1]
    lengths = np.linalg.solve(np.column_stack([dirs[free[0]], dirs[free[1]]]), -end)
    if (lengths <= 0).any():
        raise ValueError(f"closing straights would have lengths {lengths}")
    out = list(pieces)
    for i, length in zip(free, lengths):
        out[i] = Piece(float(length))
    return out


def _dart_gp() -> tuple[list[Piece], bool, float]:
    pieces = (straight(900.0, free=True)                                # main straight, east
              + corner(150.0, 90.0, 50.0)                               # fast sweeper
              + straight(150.0)
              + corner(300.0, -30.0, 60.0)                              # fast sweeper
              + corner(80.0, 120.0, 40.0)
              + straight(800.0)
              + corner(35.0, -25.0, 10.0) + corner(35.0, 25.0, 10.0)    # chicane
              + straight(300.0)
              + corner(17.0, 180.0, 12.0)                               # hairpin
              + straight(40.0)
              + corner(60.0, -90.0, 25.0)
              + straight(150.0, free=True)
              + corner(90.0, 90.0, 35.0))
    return pieces, True, 6.0


def _dart_short() -> tuple[list[Piece], bool, float]:
    pieces = (straight(250.0, free=True)
              + corner(30.0, 90.0, 12.0)
              + straight(200.0, free=True)
              + corner(25.0, 120.0, 10.0)
              + corner(35.0, -60.0, 12.0)
              + straight(250.0)
              + corner(20.0, 150.0, 10.0)
              + straight(220.0)
              + corner(30.0, -45.0, 12.0)
              + corner(40.0, 105.0, 15.0))
    return pieces, True, 5.0


def _dart_road() -> tuple[list[Piece], bool, float]:
    pieces = (straight(120.0)
              + corner(100.0, 40.0, 30.0)
              + straight(100.0)
              + corner(70.0, -60.0, 25.0)
              + straight(80.0)
              + corner(150.0, 35.0, 40.0)
              + straight(120.0)
              + corner(60.0, -45.0, 20.0)
              + corner(120.0, 30.0, 30.0)
              + straight(100.0))
    return pieces, False, 3.5


_LAYOUTS = {"dart-gp": _dart_gp, "dart-short": _dart_short, "dart-road": _dart_road}


def builtin_track_names() -> list[str]:
    """Names of the built-in tracks (the default first)."""
    return list(_LAYOUTS)


@lru_cache(maxsize=8)
def builtin_track(name: str) -> Track:
    """The built-in track ``name`` (constructed once, then cached; tracks are immutable)."""
    if name not in _LAYOUTS:
        raise TrackError(f"unknown built-in track {name!r} "
                         f"(built-in: {', '.join(builtin_track_names())})")
    pieces, closed, half_width = _LAYOUTS[name]()
    xy = layout_points(pieces, closed)
    return Track.from_centerline(name, xy, half_width, half_width, closed=closed,
                                 source="builtin")
