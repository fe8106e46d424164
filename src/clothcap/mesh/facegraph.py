"""The triangles' edge-adjacency graph and a breadth-first tree over it.

Hole filling unfolds a patch of the garment into the plane triangle by triangle
(``holes.flat_layout``), and MeshIK unwraps rotation logarithms triangle by triangle
(``meshik.rotation_logs``); both walk the same tree: per connected component a root triangle,
then every triangle after the edge neighbour it was reached from, level by level.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from clothcap.pattern.garment import face_neighbours

__all__ = ["face_graph", "face_tree"]


def face_graph(faces: np.ndarray) -> sp.csr_matrix:
    """The triangles' edge adjacency as a sparse graph.

    Parameters
    ----------
    faces : (m, 3) int, triangles of a manifold mesh (``face_neighbours``)

    Returns
    -------
    (m, m) csr_matrix, 1 where two triangles share an edge
    """
    nbr = face_neighbours(faces)
    m = len(nbr)
    rows = np.repeat(np.arange(m), 3)
    cols = nbr.reshape(-1)
    keep = cols >= 0
    return sp.csr_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(m, m))


def face_tree(
    faces: np.ndarray, root_cost: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A breadth-first tree over edge-adjacent triangles, one root per connected component.

    Parameters
    ----------
    faces : (m, 3) int, triangles of a manifold mesh
    root_cost : (m,) float or None; each component's root is its triangle of least cost (ties:
        the lowest index); None: the lowest index

    Returns
    -------
    roots : (c,) int, one per component, in the order of the components' labels
    depth : (m,) int64, steps from the component's root (0 at the roots)
    parent : (m,) int, the triangle each was reached from (negative at the roots)

    Examples
    --------
    >>> import numpy as np
    >>> roots, depth, parent = face_tree(np.array([[0, 1, 2], [2, 1, 3], [2, 3, 4]]))
    >>> roots.tolist(), depth.tolist(), parent[1:].tolist()
    ([0], [0, 1, 2], [0, 1])
    """
    graph = face_graph(faces)
    _, label = connected_components(graph, directed=False)
    cost = np.arange(len(label)) if root_cost is None else root_cost
    order = np.lexsort((cost, label))
    roots = order[np.r_[0, np.flatnonzero(np.diff(label[order])) + 1]]
    depth, parent = dijkstra(
        graph,
        directed=False,
        indices=roots,
        unweighted=True,
        min_only=True,
        return_predecessors=True,
    )[:2]
    return roots, depth.astype(np.int64), parent
