"""Proxy points for skeleton joints inside a captured cloth mesh (paper section 6.2).

Captured meshes hold only points on the cloth, not the joints. Each proxy joint becomes an
extra vertex of the mesh, joined by a fan of triangles to the ring of cloth vertices nearest
it in every basis mesh; MeshIK's deformation gradients then carry the joint's place relative
to the cloth around it, and the proxies serve as its constraints.

The fan's rims join vertices a few steps apart around the ring (never a cloth edge), so
every edge of the extended mesh still borders at most two triangles, as MeshIK's rotation
unwrapping needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Proxies", "attach_proxies", "with_proxies"]


@dataclass(frozen=True)
class Proxies:
    """Joints inserted into a cloth mesh as extra vertices.

    Attributes
    ----------
    joint_names : (P,) str
        The proxied joints; proxy p is vertex ``n_cloth_vertices + p``.
    n_cloth_vertices : int
        V, vertices of the cloth mesh.
    attached : (P, a) int
        The cloth vertices each proxy is joined to.
    faces : (F, 3) int
        The proxies' triangles, vertex ids of the extended mesh (V + P).
    """

    joint_names: tuple[str, ...]
    n_cloth_vertices: int
    attached: np.ndarray
    faces: np.ndarray

    @property
    def vertex_ids(self) -> np.ndarray:
        """(P,) int, the proxies' vertex ids in the extended mesh."""
        return self.n_cloth_vertices + np.arange(len(self.joint_names))


def attach_proxies(
    faces: np.ndarray,
    meshes: np.ndarray,
    joints: np.ndarray,
    joint_names: tuple[str, ...] | list[str],
    *,
    n_attached: int = 12,
) -> Proxies:
    """Join each joint to its nearest ring of cloth vertices by a fan of triangles.

    Parameters
    ----------
    faces : (M, 3) int
        The cloth's triangles.
    meshes : (k, V, 3) float, metres
        The basis meshes.
    joints : (k, P, 3) float, metres
        Each basis mesh's joint positions (same frame as it).
    joint_names : sequence of str
        P names.
    n_attached : int
        Cloth vertices per proxy, in [5, V]: those nearest the joint on average over the basis
        meshes.

    Returns
    -------
    Proxies
        Proxy vertex ``V + p`` for joint p, its attached vertices and its fan of triangles.
    """
    faces = np.asarray(faces)
    meshes = np.asarray(meshes, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    names = tuple(str(n) for n in joint_names)
    if meshes.ndim != 3 or meshes.shape[2] != 3 or len(meshes) == 0:
        raise ValueError(f"meshes must be (k, V, 3) with k > 0, got {meshes.shape}")
    k, v = meshes.shape[:2]
    if joints.shape != (k, len(names), 3) or len(names) == 0:
        raise ValueError(f"joints must be ({k}, {len(names)}, 3), got {joints.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= v:
        raise ValueError(f"faces must be (M, 3) vertex ids in [0, {v})")
    if not (np.isfinite(meshes).all() and np.isfinite(joints).all()):
        raise ValueError("meshes and joints must be finite")
    n_attached = int(n_attached)
    if not 5 <= n_attached <= v:
        raise ValueError(f"n_attached must be in [5, {v}], got {n_attached}")

    # (P, V): mean distance over the basis of each cloth vertex to each joint.
    distance = np.linalg.norm(meshes[:, None] - joints[:, :, None], axis=-1).mean(axis=0)
    attached = np.argsort(distance, axis=1, kind="stable")[:, :n_attached]
    cloth_edges = set(_edge_keys(faces, v + len(names)).tolist())
    tris = []
    for p in range(len(names)):
        ring, offsets = _ring_order(meshes, joints[:, p], attached[p])
        attached[p] = ring
        pairs = _fan(ring, offsets, cloth_edges, v + len(names))
        if len(pairs) < 3:
            raise ValueError(f"joint {names[p]!r}: its nearest cloth vertices form no fan")
        tris.append(np.column_stack([np.full(len(pairs), v + p), pairs]))
    return Proxies(names, v, attached.astype(np.int64), np.concatenate(tris).astype(np.int64))


def with_proxies(meshes: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Extended meshes: cloth vertices then the proxies.

    Parameters
    ----------
    meshes : (..., V, 3) float, metres
        Cloth meshes.
    joints : (..., P, 3) float, metres
        The proxied joints in ``Proxies.joint_names`` order.

    Returns
    -------
    (..., V + P, 3) float, metres
        The extended meshes.
    """
    return np.concatenate([np.asarray(meshes, float), np.asarray(joints, float)], axis=-2)


def _fan(ring: np.ndarray, offsets: np.ndarray, cloth_edges: set, n: int) -> np.ndarray:
    """Rims (f, 2) of a fan around the ring: vertices a few steps apart in ring order.

    Two rows of a triangle lattice zigzag around a joint, so vertices one or two steps apart
    are often cloth edges; longer steps are tried after shorter ones. Every spoke (proxy to
    ring vertex) borders at most two fan triangles and no rim is a cloth edge or used twice.
    A ring has about a dozen vertices: plain loops are clearest here.
    """
    count = len(ring)
    uses = np.zeros(count, dtype=int)
    rims: list[tuple[int, int]] = []
    seen: set[int] = set()
    for step in (2, 3, 4):
        for i in range(count):
            j = (i + step) % count
            a, b = sorted((int(ring[i]), int(ring[j])))
            key = a * n + b
            if uses[i] >= 2 or uses[j] >= 2 or key in cloth_edges or key in seen:
                continue
            # Spokes nearly in line (a ring open on one side wraps round) make slivers.
            sine = np.linalg.norm(np.cross(offsets[i], offsets[j])) / (
                np.linalg.norm(offsets[i]) * np.linalg.norm(offsets[j]) + 1e-300
            )
            if sine < 0.1:
                continue
            rims.append((int(ring[i]), int(ring[j])))
            seen.add(key)
            uses[i] += 1
            uses[j] += 1
    return np.array(rims, dtype=np.int64).reshape(-1, 2)


def _edge_keys(faces: np.ndarray, n: int) -> np.ndarray:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e[:, 0].astype(np.int64) * n + e[:, 1])


def _ring_order(
    meshes: np.ndarray, joint: np.ndarray, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``ids`` sorted by angle around the joint in the plane that best fits them, and their
    mean offsets from the joint (a, 3) in that order."""
    offsets = (meshes[:, ids] - joint[:, None]).mean(axis=0)  # (a, 3), mean over the basis
    _, _, vt = np.linalg.svd(offsets - offsets.mean(axis=0))
    order = np.argsort(np.arctan2(offsets @ vt[1], offsets @ vt[0]), kind="stable")
    return ids[order], offsets[order]
