"""Pixel-centre ray casts against a translated scene: the source of every ground-truth map.

Ground truth is never read from a filtered film: each value comes from one `scene.ray_intersect`
(or `scene.ray_test`) along an exact contract ray (float64 in numpy, float32 in Mitsuba). Measured on
analytic scenes, Mitsuba's float32 hit distance is within ~1.2e-7 relative of the exact one
(tests/rigsim/render/test_groundtruth.py), which is the precision of the float32 TIFF anyway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .translate import MitsubaScene

CHUNK_RAYS = 1 << 21
"""Rays per Mitsuba call: bounds the memory of a 4 x 768 x 800 cast (~40 bytes a ray and hit)."""

EDGE_PROBE_RAD = 2e-6
"""Angle (radians) by which `RayCaster.cast` tilts its edge-probe rays off each ray.

Embree's float32 ray-triangle test is not watertight: a ray through the shared edge (or vertex) of two
triangles can miss both and reach the surface behind (measured: 26 of the 152 ERP pixels of a 2 cm
16-sided pole whose edge lies exactly on an ERP column reached its back face, 8 more the wall behind it).
Every ray is therefore cast again tilted by this angle in two perpendicular directions: at least one
of the two leaves any edge the ray lies on. At 20 m the tilt is 40 micrometres, far below a pixel."""
EDGE_PROBE_REL = 1e-4
"""A probe's hit replaces the ray's own only when it is nearer by more than this fraction of the range
(a leak skips a whole surface; float32 noise between neighbouring rays is ~1e-7 relative)."""


@dataclass
class RayHits:
    """First hits of a batch of rays, shape (...) like the rays.

    hit: bool. range_m: float64 distance along the (unit) ray, 0 where no hit.
    object_index: int32 index into scene.objects, -1 where no hit.
    normal: (..., 3) float32 unit geometric normal (rig frame) as Mitsuba reports it (winding side),
        0 where no hit.
    """

    hit: np.ndarray
    range_m: np.ndarray
    object_index: np.ndarray
    normal: np.ndarray

    def points(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(..., 3) float64 hit points origin + range * dir (origin where no hit)."""
        return np.asarray(origins, np.float64) + self.range_m[..., None] * np.asarray(dirs, np.float64)

    def facing_normal(self, dirs: np.ndarray) -> np.ndarray:
        """Geometric normals flipped to face the ray's origin (dot(n, dir) <= 0), 0 where no hit."""
        n = self.normal.astype(np.float64)
        flip = np.einsum("...i,...i->...", n, np.asarray(dirs, np.float64)) > 0
        return np.where(flip[..., None], -n, n).astype(np.float32)


class RayCaster:
    """Casts numpy rays into a `MitsubaScene` (rig frame). Works in every variant; the scalar one
    loops in Python (slow, for the fallback only)."""

    def __init__(self, mscene: MitsubaScene) -> None:
        from .variant import mitsuba

        self.mi = mitsuba()
        self.mscene = mscene
        self.scalar = self.mi.variant().startswith("scalar")

    # -- first hits --------------------------------------------------------------------------------
    def cast(self, origins, dirs, edge_probes: bool = True) -> RayHits:
        """Rays (origins (3,) or (..., 3) metres, unit dirs (..., 3)) -> RayHits of shape (...).

        Rays with a non-finite origin or direction get no hit. With `edge_probes` (the default), rays
        that slip through a mesh edge are repaired (see `EDGE_PROBE_RAD`): where a probe tilted off the
        ray meets a surface nearer than the ray's own hit (or the ray missed), the ray takes the probe's
        surface, object and normal, and its range is the exact distance along the ray itself to the
        plane of the triangle the probe hit (range_probe * dot(n, dir_probe) / dot(n, dir)), not the
        probe's range."""
        hits = self._cast_once(origins, dirs)
        if not edge_probes:
            return hits
        d = np.asarray(dirs, np.float64)
        for probe_dirs in _tilted(d, EDGE_PROBE_RAD):
            p = self._cast_once(origins, probe_dirs)
            n = p.normal.astype(np.float64)
            cos_probe = np.einsum("...i,...i->...", n, probe_dirs)
            cos_ray = np.einsum("...i,...i->...", n, d)
            with np.errstate(divide="ignore", invalid="ignore"):
                range_on_ray = p.range_m * cos_probe / cos_ray
            # same side of the plane and not grazing: the plane correction is well defined
            usable = p.hit & (np.abs(cos_ray) > 1e-3) & (cos_probe * cos_ray > 0) & np.isfinite(range_on_ray)
            nearer = usable & (~hits.hit | (range_on_ray < hits.range_m * (1.0 - EDGE_PROBE_REL)))
            if nearer.any():
                hits = RayHits(
                    hits.hit | nearer,
                    np.where(nearer, range_on_ray, hits.range_m),
                    np.where(nearer, p.object_index, hits.object_index).astype(np.int32),
                    np.where(nearer[..., None], p.normal, hits.normal).astype(np.float32),
                )
        return hits

    def _cast_once(self, origins, dirs) -> RayHits:
        """One Mitsuba intersection per ray, no edge repair (see `cast`)."""
        dirs = np.asarray(dirs, np.float64)
        shape = dirs.shape[:-1]
        d = dirs.reshape(-1, 3)
        o = np.asarray(origins, np.float64)
        o = o if o.ndim == 1 else np.broadcast_to(o, dirs.shape).reshape(-1, 3)
        n = len(d)
        ok = np.isfinite(d).all(axis=1) & (np.isfinite(o).all() if o.ndim == 1 else np.isfinite(o).all(axis=1))
        cast = self._cast_scalar if self.scalar else self._cast_jit
        if ok.all():  # the usual case: contiguous chunks, no gathers
            parts = [
                cast(o if o.ndim == 1 else o[s : s + CHUNK_RAYS], d[s : s + CHUNK_RAYS])
                for s in range(0, n, CHUNK_RAYS)
            ]
            hit, rng, obj, nrm = (
                np.concatenate([p[i] for p in parts]) if len(parts) != 1 else parts[0][i] for i in range(4)
            )
        else:
            hit = np.zeros(n, bool)
            rng = np.zeros(n, np.float64)
            obj = np.full(n, -1, np.int32)
            nrm = np.zeros((n, 3), np.float32)
            idx = np.nonzero(ok)[0]
            for s in range(0, len(idx), CHUNK_RAYS):
                sel = idx[s : s + CHUNK_RAYS]
                hit[sel], rng[sel], obj[sel], nrm[sel] = cast(o if o.ndim == 1 else o[sel], d[sel])
        return RayHits(hit.reshape(shape), rng.reshape(shape), obj.reshape(shape), nrm.reshape(*shape, 3))

    def _cast_jit(self, o: np.ndarray, d: np.ndarray):
        """o (3,) or (n, 3), d (n, 3) -> hit (n,), range (n,) float64, object index (n,), normal (n, 3)."""
        mi = self.mi
        import drjit as dr

        origin = (
            mi.Point3f(*(float(v) for v in o)) if o.ndim == 1 else mi.Point3f(np.ascontiguousarray(o.T, np.float32))
        )
        ray = mi.Ray3f(origin, mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
        # coherent=False: with coherent=True, Embree missed ~40% of near-vertical rays whose tiny x / z
        # components had mixed signs within a packet (measured; see docs/rendering.md).
        si = self.mscene.scene.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal, coherent=False)
        valid = si.is_valid()
        reg = dr.select(valid, dr.reinterpret_array(mi.UInt32, si.shape), 0)
        t = dr.select(valid, si.t, 0.0)
        n = dr.select(valid, si.n, mi.Vector3f(0.0))
        dr.eval(reg, t, n)
        lut = self.mscene.table.registry_lut
        obj = lut[np.minimum(np.asarray(reg), len(lut) - 1)]  # registry id 0 (a miss) maps to -1
        hit = obj >= 0
        rng = np.asarray(t).astype(np.float64)
        nrm = np.asarray(n).T
        if not hit.all():
            rng[~hit] = 0.0
            nrm = np.where(hit[:, None], nrm, np.float32(0))
        return hit, rng, obj.astype(np.int32, copy=False), np.ascontiguousarray(nrm, np.float32)

    def _cast_scalar(self, o: np.ndarray, d: np.ndarray):
        mi = self.mi
        table = self.mscene.table.by_shape_id
        n = len(d)
        hit = np.zeros(n, bool)
        rng = np.zeros(n)
        obj = np.full(n, -1, np.int32)
        nrm = np.zeros((n, 3), np.float32)
        scene = self.mscene.scene
        for i in range(n):
            oi = o if o.ndim == 1 else o[i]
            si = scene.ray_intersect(mi.Ray3f(mi.Point3f(*oi), mi.Vector3f(*d[i])), mi.RayFlags.Minimal, False)
            if si.is_valid() and si.shape is not None and si.shape.id() in table:
                hit[i] = True
                rng[i] = float(si.t)
                obj[i] = table[si.shape.id()]
                nrm[i] = [float(si.n[0]), float(si.n[1]), float(si.n[2])]
        return hit, rng, obj, nrm

    # -- shadow rays -------------------------------------------------------------------------------
    def unoccluded(self, origin, points, range_tol: float) -> np.ndarray:
        """(...) bool: True where nothing lies between `origin` (3,) and `points` (..., 3) closer than
        (1 - range_tol) times their distance. The point's own surface sits at the full distance, so it
        does not occlude itself; range_tol absorbs float32 intersection error (~1e-7 relative, far more
        at grazing angles)."""
        pts = np.asarray(points)
        shape = pts.shape[:-1]
        p = pts.reshape(-1, 3)
        o = np.asarray(origin, np.float64).reshape(3)
        delta = p - o.astype(p.dtype)
        dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        out = np.ones(len(p), bool)
        idx = np.nonzero(dist > 0)[0]
        full = len(idx) == len(p)
        for s in range(0, len(idx), CHUNK_RAYS):
            sel = slice(s, s + CHUNK_RAYS) if full else idx[s : s + CHUNK_RAYS]
            dirs = delta[sel] / dist[sel, None]
            maxt = dist[sel] * (1.0 - range_tol)
            out[sel] = ~(self._test_scalar if self.scalar else self._test_jit)(o, dirs, maxt)
        return out.reshape(shape)

    def visibility_bits(
        self, points: np.ndarray, facing_normals: np.ndarray, seen_by: np.ndarray, centres: np.ndarray, range_tol: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Visibility and back-face bitmasks of surface points, as uint32 (n,).

        points (n, 3) rig frame; facing_normals (n, 3): their normals facing the viewer that found them;
        seen_by (N, n) bool: point inside camera k's FOV and image (from the contract's projection);
        centres (N, 3). Bit k of the visibility is set where seen_by[k] and `unoccluded` from centre k;
        bit k of the back-face mask where, in addition, dot(normal, centre_k - point) < 0.
        In JIT variants the whole computation is one fused Dr.Jit kernel over all cameras.
        """
        n_cam = len(centres)
        if len(points) == 0:  # nothing was hit (an empty scene, an all-sky frame): no bits to set
            return np.zeros(0, np.uint32), np.zeros(0, np.uint32)
        if self.scalar:
            vis = np.zeros(len(points), np.uint32)
            back = np.zeros(len(points), np.uint32)
            for k in range(n_cam):
                sel = np.nonzero(seen_by[k])[0]
                ok = np.zeros(len(points), bool)
                ok[sel] = self.unoccluded(centres[k], points[sel], range_tol)
                facing_away = np.einsum("ij,ij->i", facing_normals, centres[k] - points) < 0
                vis |= np.where(ok, np.uint32(1 << k), np.uint32(0))
                back |= np.where(ok & facing_away, np.uint32(1 << k), np.uint32(0))
            return vis, back
        mi = self.mi
        import drjit as dr

        x = mi.Point3f(np.ascontiguousarray(np.asarray(points).T, np.float32))
        nrm = mi.Vector3f(np.ascontiguousarray(np.asarray(facing_normals).T, np.float32))
        vis = dr.zeros(mi.UInt32, len(points))
        back = dr.zeros(mi.UInt32, len(points))
        scene = self.mscene.scene
        for k in range(n_cam):
            c = mi.Point3f(*(float(v) for v in centres[k]))
            active = mi.Bool(np.ascontiguousarray(seen_by[k]))
            delta = x - c
            dist = dr.norm(delta)
            active &= dist > 0
            ray = mi.Ray3f(c, delta / dr.select(active, dist, 1.0))
            ray.maxt = dist * (1.0 - range_tol)
            ok = active & ~scene.ray_test(ray, coherent=False, active=active)
            bit = mi.UInt32(1 << k)
            vis |= dr.select(ok, bit, 0)
            back |= dr.select(ok & (dr.dot(nrm, c - x) < 0), bit, 0)
        dr.eval(vis, back)
        return np.asarray(vis), np.asarray(back)

    def _test_jit(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray) -> np.ndarray:
        mi = self.mi
        ray = mi.Ray3f(mi.Point3f(*(float(v) for v in o)), mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
        ray.maxt = mi.Float(np.ascontiguousarray(maxt, np.float32))
        return np.asarray(self.mscene.scene.ray_test(ray, coherent=False)).astype(bool)

    def _test_scalar(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray) -> np.ndarray:
        mi = self.mi
        out = np.zeros(len(d), bool)
        for i in range(len(d)):
            ray = mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d[i]))
            ray.maxt = float(maxt[i])
            out[i] = bool(self.mscene.scene.ray_test(ray))
        return out


def _tilted(dirs: np.ndarray, angle_rad: float) -> list[np.ndarray]:
    """Two copies of the unit directions `dirs` (..., 3), each tilted by `angle_rad` off its ray, in two
    perpendicular directions about it (0.3 rad off the coordinate planes; non-finite rays stay so)."""
    d = np.asarray(dirs, np.float64)
    # a helper axis far from d: the coordinate axis of d's smallest component
    helper = np.zeros_like(d)
    with np.errstate(invalid="ignore"):
        k = np.argmin(np.abs(np.nan_to_num(d, nan=1.0)), axis=-1)
    np.put_along_axis(helper, k[..., None], 1.0, axis=-1)
    u = np.cross(d, helper)
    with np.errstate(divide="ignore", invalid="ignore"):
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(d, u)
    out = []
    for phase in (0.3, 0.3 + np.pi / 2):
        t = np.cos(phase) * u + np.sin(phase) * v
        p = d * np.cos(angle_rad) + t * np.sin(angle_rad)
        out.append(p / np.linalg.norm(p, axis=-1, keepdims=True))
    return out


class MeshOcclusion:
    """Shadow-ray (any-hit) tests against one triangle mesh given as numpy arrays.

    For geometry that is no `scenes.Scene` (e.g. a surface meshed from a depth map): callers outside
    rigsim.render get Mitsuba's ray tests without importing Mitsuba. The mesh is loaded once, in the
    variant chosen by `variant.mitsuba()`, and tested any number of times; every variant works (the
    scalar one loops in Python). Only geometry counts: both sides of a triangle occlude.

    vertices: (V, 3) finite coordinates (sent to Mitsuba as float32); faces: (F, 3) integer indices
    into vertices. F = 0 is allowed: nothing is ever occluded.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        v = np.asarray(vertices)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"MeshOcclusion: vertices must be (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
        if len(f) and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"MeshOcclusion: faces must be integer indices in [0, {len(v)})")
        self.vertex_count, self.face_count = len(v), len(f)
        self.scene = None
        self.scalar = False
        if not len(f):
            return
        from .variant import mitsuba

        mi = self.mi = mitsuba()
        self.scalar = mi.variant().startswith("scalar")
        mesh = mi.Mesh("occluder", len(v), len(f), has_vertex_normals=False, has_vertex_texcoords=False)
        params = mi.traverse(mesh)
        params["vertex_positions"] = np.ascontiguousarray(v, np.float32).ravel()
        params["faces"] = np.ascontiguousarray(f, np.uint32).ravel()
        params.update()
        self.scene = mi.load_dict({"type": "scene", "occluder": mesh})

    def occluded(self, origins, dirs, maxt) -> np.ndarray:
        """(...) bool: True where the ray origin + t * dir meets a triangle at a distance t < maxt.

        origins: (3,) or (..., 3); dirs: (..., 3) unit directions; maxt: scalar or (...), in the units of
        the vertices (inf: the whole ray). A ray with a non-finite origin or direction, or maxt <= 0 or
        NaN, is not occluded. Rays go to Mitsuba in chunks of CHUNK_RAYS (float32, incoherent)."""
        d = np.asarray(dirs, np.float64)
        shape = d.shape[:-1]
        d = d.reshape(-1, 3)
        o = np.asarray(origins, np.float64)
        o = o if o.ndim == 1 else np.broadcast_to(o, shape + (3,)).reshape(-1, 3)
        t = np.broadcast_to(np.asarray(maxt, np.float64), shape).reshape(-1)
        out = np.zeros(len(d), bool)
        if self.scene is None:
            return out.reshape(shape)
        ok = np.isfinite(d).all(axis=1) & (t > 0)
        ok &= np.isfinite(o).all() if o.ndim == 1 else np.isfinite(o).all(axis=1)
        idx = np.nonzero(ok)[0]
        test = self._test_scalar if self.scalar else self._test_jit
        for s in range(0, len(idx), CHUNK_RAYS):
            sel = idx[s : s + CHUNK_RAYS]
            out[sel] = test(o if o.ndim == 1 else o[sel], d[sel], t[sel])
        return out.reshape(shape)

    def _test_jit(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray) -> np.ndarray:
        mi = self.mi
        origin = (
            mi.Point3f(*(float(v) for v in o)) if o.ndim == 1 else mi.Point3f(np.ascontiguousarray(o.T, np.float32))
        )
        ray = mi.Ray3f(origin, mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
        ray.maxt = mi.Float(np.ascontiguousarray(maxt, np.float32))
        return np.asarray(self.scene.ray_test(ray, coherent=False)).astype(bool)

    def _test_scalar(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray) -> np.ndarray:
        mi = self.mi
        out = np.zeros(len(d), bool)
        for i in range(len(d)):
            oi = o if o.ndim == 1 else o[i]
            ray = mi.Ray3f(mi.Point3f(*(float(x) for x in oi)), mi.Vector3f(*(float(x) for x in d[i])))
            ray.maxt = float(maxt[i])
            out[i] = bool(self.scene.ray_test(ray))
        return out


__all__ = ["RayCaster", "RayHits", "MeshOcclusion", "CHUNK_RAYS"]
