"""Force chains from the contact network (thesis 6.3.8, Figs. 6-45 and 6-46).

Contacts between the spheres of two grains are summed per grain pair (the force on the first
grain of the pair). A **force chain** link is a grain-grain pair whose force magnitude exceeds
the mean magnitude over all grain-grain pairs of the frame (Fig. 6-45: links join the centres of
mass of grains in contact, drawn as cylinders whose radius is the force). Wall and fixed-bed
contacts (body -1) have no second centre and are left out. The chains of a frame are the
connected groups of links; their angle to the bed is that of each link to the x-y plane.
Rendered in 3-D with pyvista offscreen (grains translucent, links as tubes scaled by force, as
Fig. 6-46).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import RunData

__all__ = [
    "ForceChains",
    "pair_forces",
    "force_chains",
    "force_chains_of_run",
    "connected_groups",
    "render_chains",
    "link_vectors",
]

FloatArray = npt.NDArray[np.float64]


def pair_forces(body_pair: npt.ArrayLike, force: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """Grain-grain pairs (P, 2) with i < j and the summed force on i (P, 3); wall contacts dropped."""
    pair = np.asarray(body_pair, dtype=np.int64).reshape(-1, 2)
    f = np.asarray(force, dtype=np.float64).reshape(-1, 3)
    keep = (pair[:, 0] >= 0) & (pair[:, 1] >= 0) & (pair[:, 0] != pair[:, 1])
    pair, f = pair[keep], f[keep]
    flip = pair[:, 0] > pair[:, 1]
    f = np.where(flip[:, None], -f, f)
    pair = np.sort(pair, axis=1)
    if not len(pair):
        return np.zeros((0, 2), np.int64), np.zeros((0, 3))
    unique, inverse = np.unique(pair, axis=0, return_inverse=True)
    total = np.zeros((len(unique), 3))
    np.add.at(total, inverse.ravel(), f)
    return unique, total


def connected_groups(n_nodes: int, links: npt.NDArray[np.int64]) -> list[npt.NDArray[np.int64]]:
    """Connected groups (of two or more nodes) of an undirected graph given by its links (L, 2)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not len(links):
        return []
    a = coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n_nodes, n_nodes))
    _, label = connected_components(a, directed=False)
    used = np.unique(links)
    groups = []
    for lab in np.unique(label[used]):
        members = np.flatnonzero(label == lab)
        if len(members) >= 2:
            groups.append(members)
    return groups


@dataclass
class ForceChains:
    """Chains of one frame.

    Attributes
    ----------
    pairs : (P, 2) int
        All grain-grain pairs in contact.
    magnitude : (P,) float
        N, |F| per pair.
    chain : (P,) bool
        Pairs above the mean magnitude.
    groups : list of int arrays
        Grains of each connected chain.
    link_angle : (L,) float
        deg, angle of each chain link to the x-y plane.
    """

    time: float
    pairs: npt.NDArray[np.int64]
    magnitude: FloatArray
    chain: npt.NDArray[np.bool_]
    groups: list[npt.NDArray[np.int64]]
    link_angle: FloatArray

    @property
    def mean_force(self) -> float:
        return float(self.magnitude.mean()) if len(self.magnitude) else 0.0

    def numbers(self) -> dict:
        return {
            "time_s": self.time,
            "grain_pairs_in_contact": int(len(self.pairs)),
            "mean_pair_force_N": self.mean_force,
            "chain_links": int(self.chain.sum()),
            "chain_groups": len(self.groups),
            "largest_chain_grains": max((len(g) for g in self.groups), default=0),
            "chain_force_mean_N": float(self.magnitude[self.chain].mean()) if self.chain.any() else None,
            "chain_link_angle_to_bed_mean_deg": float(self.link_angle.mean()) if len(self.link_angle) else None,
        }


def link_vectors(position: FloatArray, links: npt.NDArray[np.int64], period: float | None = None) -> FloatArray:
    """Centre-to-centre vectors (L, 3) of linked grains; the nearest image in x when x is periodic."""
    seg = position[links[:, 1]] - position[links[:, 0]] if len(links) else np.zeros((0, 3))
    if period is not None and len(seg):
        seg[:, 0] -= period * np.round(seg[:, 0] / period)
    return seg


def force_chains(
    n_bodies: int,
    position: FloatArray,
    body_pair: npt.ArrayLike,
    force: npt.ArrayLike,
    time: float = 0.0,
    period: float | None = None,
) -> ForceChains:
    """Force chains of one frame (see the module docstring); ``position`` (N, 3) the centres of mass,
    ``period`` (m) the box length when x is periodic (links then join the nearest images)."""
    pairs, total = pair_forces(body_pair, force)
    mag = np.linalg.norm(total, axis=1)
    chain = mag > mag.mean() if len(mag) else np.zeros(0, bool)
    links = pairs[chain]
    seg = link_vectors(position, links, period)
    length = np.linalg.norm(seg, axis=1)
    angle = np.degrees(np.arcsin(np.clip(np.abs(seg[:, 2]) / np.where(length > 0, length, 1.0), 0.0, 1.0)))
    return ForceChains(float(time), pairs, mag, chain, connected_groups(n_bodies, links), angle)


def force_chains_of_run(run: RunData, frame: int) -> ForceChains:
    pair, force, _point = run.contacts(frame)
    return force_chains(
        run.n_bodies, run.body("position")[frame], pair, force, float(run.time[frame]), period=run.x_period
    )


def render_chains(
    result: ForceChains,
    position: FloatArray,
    diameter: FloatArray,
    alive=None,
    size=(900, 600),
    period: tuple[float, float] | None = None,
) -> bytes:
    """PNG bytes of a 3-D view: grains as translucent spheres, chain links as tubes of radius ~ force.

    ``period`` = (x_lower, length) folds the grains of a periodic flume into the box.
    """
    import pyvista as pv

    position = np.array(position, dtype=np.float64)
    if period is not None:
        position[:, 0] = period[0] + np.mod(position[:, 0] - period[0], period[1])
    pv.OFF_SCREEN = True
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    plotter.set_background("white")
    alive = np.ones(len(position), bool) if alive is None else alive
    if alive.any():
        cloud = pv.PolyData(position[alive])
        cloud["diameter"] = diameter[alive]
        glyphs = cloud.glyph(
            scale="diameter", orient=False, geom=pv.Sphere(radius=0.5, theta_resolution=16, phi_resolution=12)
        )
        plotter.add_mesh(glyphs, color="tan", opacity=0.35)
    links = result.pairs[result.chain]
    if len(links):
        mags = result.magnitude[result.chain]
        r_max = 0.25 * float(np.min(diameter))
        seg = link_vectors(position, links, None if period is None else period[1])
        for (i, _j), m, d in zip(links, mags, seg, strict=True):
            line = pv.Line(position[i], position[i] + d)
            plotter.add_mesh(line.tube(radius=max(1e-4, r_max * m / mags.max())), color="tab:cyan")
    lo = position[alive].min(axis=0) if alive.any() else np.zeros(3)
    hi = position[alive].max(axis=0) if alive.any() else np.ones(3)
    plotter.add_mesh(pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], lo[2])), color="lightgray", opacity=0.2)
    plotter.camera_position = "iso"
    plotter.add_text(
        f"force chains, t = {result.time:.3g} s ({len(links)} links above the mean)", font_size=10, color="black"
    )
    image = plotter.screenshot(return_img=True)
    plotter.close()
    import io

    from matplotlib.image import imsave

    buf = io.BytesIO()
    imsave(buf, image, format="png")
    return buf.getvalue()
