"""Convex collision shapes of a mesh for PyBullet (V-HACD, CoACD or its hull), cached in memory and on disk."""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import trimesh

from scenegrasp.grasps.physics.config import PhysicsConfig
from scenegrasp.utils.io import write_text_atomic


@dataclass(frozen=True)
class _ObjectModel:
    """Collision model of one mesh: an OBJ of convex hulls (mesh frame) + mass properties."""

    obj_path: str
    n_hulls: int
    volume: float  # m^3
    com: np.ndarray  # (3,) centre of mass, mesh frame


_MEMORY_CACHE: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}  # key -> (verts, faces)

_MEMORY_CACHE_SIZE = 512  # objects per process

_CACHE_STATS: Counter[str] = Counter()  # "computed", "memory", "disk": for tests and logs


def _decomposition_key(vertices: np.ndarray, faces: np.ndarray, config: PhysicsConfig) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    settings = (
        config.decomposition,
        config.vhacd_resolution,
        config.vhacd_concavity,
        config.vhacd_max_vertices_per_hull,
        config.vhacd_depth,
        config.coacd_threshold,
        config.coacd_mcts_iterations,
        config.coacd_mcts_nodes,
        config.coacd_preprocess_resolution,
    )
    h.update(repr(settings).encode())
    return h.hexdigest()


def _write_hulls_obj(path: Path, hulls: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
    """Write hulls [(verts (V,3), faces (F,3))] as one OBJ with an ``o`` group each, atomically."""
    lines: list[str] = []
    offset = 1
    for i, (v, f) in enumerate(hulls):
        lines.append(f"o hull_{i}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v)
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in f)
        offset += len(v)
    write_text_atomic(path, "\n".join(lines) + "\n")


def _read_hulls_obj(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Parse an OBJ with one ``o`` group per convex part (V-HACD output or ours)."""
    groups: list[tuple[list[list[float]], list[list[int]]]] = []
    verts: list[list[float]] = []
    vert_group: list[int] = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "o" or (parts[0] == "v" and not groups):
            groups.append(([], []))
            if parts[0] == "o":
                continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
            vert_group.append(len(groups) - 1)
            groups[-1][0].append(verts[-1])
        elif parts[0] == "f":
            groups[-1][1].append([int(tok.split("/")[0]) - 1 for tok in parts[1:4]])
    out: list[tuple[np.ndarray, np.ndarray]] = []
    start = 0
    for gv, gf in groups:
        v = np.asarray(gv, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(gf, dtype=np.int64).reshape(-1, 3) - start
        start += len(gv)
        if len(v) >= 4:
            out.append((v, f))
    return out


@contextmanager
def _silence_stdout() -> Iterator[None]:
    """V-HACD prints progress from C++ straight to fd 1: redirect it to /dev/null."""
    try:
        fd = os.dup(1)
    except OSError:  # no usable stdout
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            try:
                yield
            finally:
                os.dup2(fd, 1)
    finally:
        os.close(fd)


def _run_vhacd(mesh: trimesh.Trimesh, config: PhysicsConfig, client: int) -> list[trimesh.Trimesh]:
    with tempfile.TemporaryDirectory(prefix="scenegrasp_vhacd_") as tmp:
        src, dst, log = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src)
        with _silence_stdout():
            pb.vhacd(
                src,
                dst,
                log,
                concavity=config.vhacd_concavity,
                resolution=config.vhacd_resolution,
                maxNumVerticesPerCH=config.vhacd_max_vertices_per_hull,
                depth=config.vhacd_depth,
                physicsClientId=client,
            )
        if not os.path.isfile(dst):
            raise RuntimeError(
                "V-HACD produced no output; set PhysicsConfig(decomposition='convex_hull') to "
                "use the convex hull instead"
            )
        parts = _read_hulls_obj(Path(dst))
    hulls = []
    for v, _ in parts:
        try:
            hulls.append(trimesh.convex.convex_hull(v))
        except Exception:  # degenerate (flat) part: skip it
            continue
    if not hulls:
        raise RuntimeError(
            "V-HACD returned no usable convex part; set PhysicsConfig(decomposition="
            "'convex_hull') to use the convex hull instead"
        )
    return hulls


def _run_coacd(mesh: trimesh.Trimesh, config: PhysicsConfig) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=config.coacd_threshold,
        mcts_iterations=config.coacd_mcts_iterations,
        mcts_nodes=config.coacd_mcts_nodes,
        preprocess_resolution=config.coacd_preprocess_resolution,
        seed=0,
    )
    hulls = []
    for v, _ in parts:
        try:
            hulls.append(trimesh.convex.convex_hull(np.asarray(v)))
        except Exception:  # degenerate (flat) part: skip it
            continue
    if not hulls:
        raise RuntimeError("CoACD returned no usable convex part; try decomposition='vhacd'")
    return hulls


def convex_decomposition(
    mesh: trimesh.Trimesh,
    config: PhysicsConfig = PhysicsConfig(),  # noqa: B008 (a frozen dataclass)
    client: int | None = None,
) -> list[trimesh.Trimesh]:
    """Convex parts of ``mesh`` (same frame and units), as PhysicsGraspChecker simulates them.

    A convex mesh is returned as its own hull; a concave one is decomposed as
    ``config.decomposition`` says: V-HACD, CoACD, the tighter of both (``"best"``), or its
    convex hull (``"convex_hull"``). Results are
    cached in memory per process and, with ``config.cache_dir``, on disk as ``<sha1>.obj``.
    ``client``: a PyBullet client to run V-HACD in (a temporary one when None).
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(vertices) < 4 or len(faces) < 4:
        raise ValueError(f"mesh is degenerate: {len(vertices)} vertices, {len(faces)} faces")
    # Decompose (and cache) the mesh normalised to unit bbox diagonal: one decomposition then
    # serves every metric scale of a canonical object.
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre, diag = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise ValueError("mesh is degenerate: zero bounding-box diagonal")
    unit_vertices = (vertices - centre) / diag
    # rounded so that the same canonical mesh scaled by any factor hits the same entry
    key = _decomposition_key(np.round(unit_vertices, 9), faces, config)

    def to_mesh_frame(parts: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[trimesh.Trimesh]:
        return [trimesh.Trimesh(v * diag + centre, f, process=False) for v, f in parts]

    if key in _MEMORY_CACHE:
        _CACHE_STATS["memory"] += 1
        return to_mesh_frame(list(zip(*_MEMORY_CACHE[key])))
    disk = Path(config.cache_dir) / f"{key}.obj" if config.cache_dir else None
    if disk is not None and disk.is_file():
        _CACHE_STATS["disk"] += 1
        parts = _read_hulls_obj(disk)
    else:
        _CACHE_STATS["computed"] += 1
        unit = trimesh.Trimesh(unit_vertices, faces, process=False)
        if mesh.is_convex or config.decomposition == "convex_hull":
            hulls = [unit.convex_hull]
        else:
            candidates = []
            if config.decomposition in ("best", "vhacd"):
                own = client is None
                cid: int = pb.connect(pb.DIRECT) if client is None else client
                try:
                    candidates.append(_run_vhacd(unit, config, cid))
                finally:
                    if own:
                        pb.disconnect(physicsClientId=cid)
            if config.decomposition in ("best", "coacd"):
                candidates.append(_run_coacd(unit, config))
            hulls = min(candidates, key=lambda parts: sum(h.volume for h in parts))
        parts = [(np.asarray(h.vertices), np.asarray(h.faces)) for h in hulls]
        if disk is not None:
            _write_hulls_obj(disk, parts)
    while len(_MEMORY_CACHE) >= _MEMORY_CACHE_SIZE:  # drop the oldest entries
        _MEMORY_CACHE.pop(next(iter(_MEMORY_CACHE)))
    _MEMORY_CACHE[key] = ([v for v, _ in parts], [f for _, f in parts])
    return to_mesh_frame(parts)
