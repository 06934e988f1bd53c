"""Composite families built as unions of convex parts: mug, bottle, goblet, plane, spray_bottle.

Each generator lists convex parts (point sets), unions their hulls with the manifold boolean engine
for the watertight visual mesh, and returns the hulls' vertices as the convex collision pieces, so no
convex decomposition is needed. Hollow walls are rings of staves, so a mug's cavity stays open in
collision (Drake point contact would otherwise treat the whole mesh as its convex hull).
Frame M: origin at the centre of mass, +z up; the mug's handle and the spray head's nozzle point +x,
the plane's nose points +x and its wings span y. Parameters are metres.
"""

from __future__ import annotations

import numpy as np

from dexgrasp_system.objects.meshing import (
    MeshAndPieces,
    box_points,
    centre_on_com,
    frustum_points,
    positive,
    ring,
    ring_staves,
    uniform,
    union_of_parts,
)

WALL_STAVES = 24  # staves per hollow wall: an inner chord sags only 1% of the radius
ROUND_SECTIONS = 48  # polygon sides of solid round parts
HANDLE_SEGMENTS = 8  # convex segments along a mug handle's half-ellipse
OVERLAP = 5e-4  # stacked parts overlap by 0.5 mm: a union of merely touching solids may stay in pieces


def _along_x(points: np.ndarray) -> np.ndarray:
    """Rotates points built along +z so that +z maps to +x (a +90 degree turn about y)."""
    return np.stack([points[:, 2], points[:, 1], -points[:, 0]], axis=1)


def _finish(parts: list[np.ndarray]) -> MeshAndPieces:
    return centre_on_com(*union_of_parts(parts))


def _params(params: dict, family: str, keys: tuple[str, ...]) -> list[float]:
    return [positive(params, k, family) for k in keys]


def _require(ok: bool, family: str, message: str) -> None:
    if not ok:
        raise ValueError(f"{family}: {message}")


MUG_KEYS = ("radius", "height", "wall", "bottom", "handle_reach", "handle_thickness", "handle_width")


def mug_handle(radius: float, height: float, wall: float, reach: float, thickness: float,
               width: float) -> list[np.ndarray]:
    """A half-ellipse handle on the +x side as HANDLE_SEGMENTS convex segments; both ends sit inside the wall."""
    centre = np.array([radius - wall / 2, 0.0, height / 2])
    ax, az = reach + wall / 2, 0.3 * height
    phi = np.linspace(np.pi / 2, -np.pi / 2, HANDLE_SEGMENTS + 1)
    path = centre + np.stack([ax * np.cos(phi), np.zeros_like(phi), az * np.sin(phi)], axis=1)
    tangent = np.stack([-ax * np.sin(phi), np.zeros_like(phi), az * np.cos(phi)], axis=1)
    normal = np.stack([tangent[:, 2], np.zeros_like(phi), -tangent[:, 0]], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    y = np.array([0.0, width / 2, 0.0])
    sections = [np.array([p + s * thickness / 2 * n + t * y for s in (-1, 1) for t in (-1, 1)])
                for p, n in zip(path, normal, strict=True)]
    return [np.concatenate([a, b]) for a, b in zip(sections[:-1], sections[1:], strict=True)]


def make_mug(params: dict, seed: int = 0) -> MeshAndPieces:
    """An open cup (outer radius, height, wall and bottom thickness) with a handle on +x.

    The handle reaches handle_reach beyond the wall; its cross-section is handle_thickness (in the
    handle's plane) by handle_width (along y).
    """
    R, H, w, b, reach, t, width = _params(params, "mug", MUG_KEYS)
    _require(w < R / 2 and b < H / 2, "mug", f"wall={w} must be < radius/2 and bottom={b} < height/2")
    # The bottom disc's polygon edges must lie inside the wall, between its inner and outer faces.
    _require((R - w / 2) * np.cos(np.pi / WALL_STAVES) > R - w, "mug", f"wall={w} is too thin for radius={R}")
    _require(0.3 * H + t / 2 < H / 2 - b, "mug", f"handle_thickness={t} too large for height={H}")
    parts = ring_staves((R - w, R - w), (R, R), 0.0, H, WALL_STAVES)
    parts.append(frustum_points(R - w / 2, R - w / 2, 0.0, b, WALL_STAVES))
    parts += mug_handle(R, H, w, reach, t, width)
    return _finish(parts)


def sample_mug(rng: np.random.Generator) -> dict:
    R, H = uniform(rng, 0.03, 0.05), uniform(rng, 0.06, 0.14)
    return {"radius": R, "height": H, "wall": uniform(rng, 0.004, 0.006), "bottom": uniform(rng, 0.004, 0.008),
            "handle_reach": uniform(rng, 0.015, 0.03), "handle_thickness": uniform(rng, 0.006, 0.01),
            "handle_width": uniform(rng, 0.008, 0.015)}


BOTTLE_KEYS = ("width", "depth", "height", "neck_radius", "neck_height", "shoulder_height")


def bottle_parts(W: float, D: float, body_height: float, shoulder: float, neck_radius: float,
                 neck_height: float, family: str) -> list[np.ndarray]:
    """Elliptic body (W along x, D along y) from z = 0, a shoulder tapering to the neck, and the neck."""
    _require(neck_radius < min(W, D) / 2, family, f"neck_radius={neck_radius} must be < min(width, depth)/2")
    _require(body_height > 0, family, "height must exceed shoulder_height + neck_height (+ head)")
    z1, z2, n = body_height, body_height + shoulder, ROUND_SECTIONS
    return [np.concatenate([ring(W / 2, D / 2, 0.0, n), ring(W / 2, D / 2, z1, n)]),
            np.concatenate([ring(W / 2, D / 2, z1 - OVERLAP, n), ring(neck_radius, neck_radius, z2, n)]),
            frustum_points(neck_radius, neck_radius, z2 - OVERLAP, z2 + neck_height, n)]


def make_bottle(params: dict, seed: int = 0) -> MeshAndPieces:
    """A closed bottle: elliptic body (width x depth), shoulder and neck; total height along +z."""
    W, D, H, rn, hn, hs = _params(params, "bottle", BOTTLE_KEYS)
    return _finish(bottle_parts(W, D, H - hs - hn, hs, rn, hn, "bottle"))


def sample_bottle(rng: np.random.Generator) -> dict:
    W = uniform(rng, 0.05, 0.10)
    D = max(0.045, round(W * float(rng.uniform(0.6, 1.0)), 4))
    return {"width": W, "depth": D, "height": uniform(rng, 0.12, 0.25),
            "neck_radius": uniform(rng, 0.01, min(0.02, 0.3 * D)), "neck_height": uniform(rng, 0.015, 0.04),
            "shoulder_height": uniform(rng, 0.02, 0.05)}


GOBLET_KEYS = ("base_radius", "base_height", "stem_radius", "stem_height", "bowl_bottom_radius", "bowl_radius",
               "bowl_height", "wall")


def make_goblet(params: dict, seed: int = 0) -> MeshAndPieces:
    """A base disc, a stem and an open, frustum-shaped bowl (outer radii bowl_bottom_radius -> bowl_radius)."""
    rb, tb, rs, hst, r0, r1, hb, w = _params(params, "goblet", GOBLET_KEYS)
    _require(rs < min(rb, r0), "goblet", f"stem_radius={rs} must be < base_radius and bowl_bottom_radius")
    _require(w < r0 / 2 and 2 * w < hb / 2, "goblet", f"wall={w} too thick for the bowl")
    z0 = tb + hst
    floor = 2 * w
    r_floor = r0 + (r1 - r0) * floor / hb
    parts = [frustum_points(rb, rb, 0.0, tb, ROUND_SECTIONS),
             frustum_points(rs, rs, tb - OVERLAP, z0 + OVERLAP, ROUND_SECTIONS // 2),
             frustum_points(r0, r_floor, z0, z0 + floor, WALL_STAVES)]
    parts += ring_staves((r0 - w, r1 - w), (r0, r1), z0, z0 + hb, WALL_STAVES)
    return _finish(parts)


def sample_goblet(rng: np.random.Generator) -> dict:
    r1 = uniform(rng, 0.03, 0.05)
    return {"base_radius": round(r1 * float(rng.uniform(0.6, 0.95)), 4), "base_height": uniform(rng, 0.004, 0.008),
            "stem_radius": uniform(rng, 0.004, 0.008), "stem_height": uniform(rng, 0.03, 0.09),
            "bowl_bottom_radius": round(r1 * float(rng.uniform(0.45, 0.8)), 4), "bowl_radius": r1,
            "bowl_height": uniform(rng, 0.05, 0.10), "wall": uniform(rng, 0.003, 0.005)}


PLANE_KEYS = ("length", "fuselage_radius", "span", "chord", "wing_thickness", "fin_height", "fin_chord", "tail_span")


def _wing(x_root: float, chord: float, span: float, thickness: float, z: float) -> np.ndarray:
    """A tapered, swept-back wing pair as one convex slab: root chord at y = 0, 0.6 chord at the tips."""
    root = [(x_root + s * chord / 2, 0.0) for s in (-1, 1)]
    tips = [(x_root - 0.2 * chord + s * 0.3 * chord, y) for s in (-1, 1) for y in (-span / 2, span / 2)]
    return np.array([(x, y, z + h * thickness / 2) for x, y in root + tips for h in (-1, 1)])


def make_plane(params: dict, seed: int = 0) -> MeshAndPieces:
    """A toy plane: capsule fuselage along x (nose +x), wings along y, tailplane and a vertical fin."""
    L, rf, S, c, tw, hf, cf, st = _params(params, "plane", PLANE_KEYS)
    _require(L > 2 * rf + cf and c < L / 2, "plane", f"length={L} too short for fuselage_radius, chord and fin")
    _require(tw < rf and hf > rf, "plane", f"need wing_thickness={tw} < fuselage_radius={rf} < fin_height={hf}")
    _require(S > 2 * rf and st > 2 * rf, "plane", "span and tail_span must exceed the fuselage diameter")
    n = ROUND_SECTIONS // 2
    t = np.linspace(0, np.pi / 2, n // 4 + 1)[:-1]
    # Capsule fuselage along +z (hemispheres as stacked rings plus the two tips), turned to +x.
    rings = [ring(rf * np.cos(a), rf * np.cos(a), s * (L / 2 - rf + rf * np.sin(a)), n) for s in (-1, 1) for a in t]
    fuselage = _along_x(np.concatenate([*rings, [[0.0, 0.0, -L / 2], [0.0, 0.0, L / 2]]]))
    x_tail = -L / 2 + rf + 0.5 * cf
    fin = np.array([(x, y, z) for x, z in ((x_tail - cf / 2, 0.0), (x_tail + cf / 2, 0.0), (x_tail - cf / 2, hf),
                                           (x_tail, hf)) for y in (-tw / 2, tw / 2)])
    parts = [fuselage, _wing(0.05 * L, c, S, tw, 0.0), _wing(x_tail + 0.1 * cf, 0.8 * cf, st, tw, 0.0), fin]
    return _finish(parts)


def sample_plane(rng: np.random.Generator) -> dict:
    L, rf = uniform(rng, 0.12, 0.25), uniform(rng, 0.01, 0.02)
    return {"length": L, "fuselage_radius": rf, "span": uniform(rng, 0.10, 0.25),
            "chord": uniform(rng, 0.03, min(0.06, 0.3 * L)), "wing_thickness": uniform(rng, 0.005, 0.009),
            "fin_height": uniform(rng, 0.03, 0.05), "fin_chord": uniform(rng, 0.025, 0.045),
            "tail_span": uniform(rng, 0.06, 0.10)}


SPRAY_KEYS = ("body_width", "body_depth", "body_height", "shoulder_height", "neck_radius", "neck_height",
              "head_length", "head_width", "head_height", "nozzle_length", "nozzle_radius", "trigger_length")


def make_spray_bottle(params: dict, seed: int = 0) -> MeshAndPieces:
    """A bottle (elliptic body, shoulder, neck) under a trigger head that reaches forward (+x), with a
    nozzle at its front and a trigger hanging below it."""
    W, D, hb, hs, rn, hn, lh, wh, th, ln, rz, lt = _params(params, "spray_bottle", SPRAY_KEYS)
    _require(lh > 2 * rn + 0.02, "spray_bottle", f"head_length={lh} must exceed the neck diameter + 2 cm")
    _require(rz < th / 2 and wh > 2 * rz, "spray_bottle", f"nozzle_radius={rz} too large for the head")
    parts = bottle_parts(W, D, hb, hs, rn, hn, "spray_bottle")
    z_head = hb + hs + hn
    x0 = -(rn + 0.005)
    x_front = x0 + lh
    parts.append(box_points((x0, -wh / 2, z_head - OVERLAP), (x_front, wh / 2, z_head + th)))
    nozzle = _along_x(frustum_points(rz, rz, x_front - 0.002, x_front + ln, ROUND_SECTIONS // 2))
    parts.append(nozzle + [0.0, 0.0, z_head + 0.7 * th])
    parts.append(box_points((x_front - 0.016, -wh / 3, z_head - lt), (x_front - 0.004, wh / 3, z_head + 0.002)))
    return _finish(parts)


def sample_spray_bottle(rng: np.random.Generator) -> dict:
    W = uniform(rng, 0.05, 0.09)
    D = max(0.045, round(W * float(rng.uniform(0.6, 1.0)), 4))
    rn = uniform(rng, 0.01, min(0.016, 0.3 * D))
    return {"body_width": W, "body_depth": D, "body_height": uniform(rng, 0.09, 0.14),
            "shoulder_height": uniform(rng, 0.01, 0.03), "neck_radius": rn, "neck_height": uniform(rng, 0.01, 0.03),
            "head_length": round(2 * rn + float(rng.uniform(0.03, 0.05)), 4), "head_width": uniform(rng, 0.02, 0.03),
            "head_height": uniform(rng, 0.03, 0.045), "nozzle_length": uniform(rng, 0.005, 0.015),
            "nozzle_radius": uniform(rng, 0.003, 0.005), "trigger_length": uniform(rng, 0.02, 0.035)}
