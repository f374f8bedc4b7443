"""Hair cards: the strands as textured polygon ribbons with levels of detail.

Real-time engines (Unity, Unreal, Godot, three.js on a phone) do not draw 10,000 line
strips as hair; they draw a few hundred *hair cards* — quads strips with a strand
texture whose alpha cuts out the gaps.  :func:`build_cards` makes them from a
reconstruction:

1. **Wisps.**  The strands are clustered (mini-batch k-means on 8 resampled points per
   strand, the root weighted twice) into as many wisps as the level has cards.
2. **Ribbons.**  Each wisp's centre strand (the members' mean at equal arc-length
   fractions) carries a ribbon of quads.  The ribbon lies across the strand and along
   the head surface — its plane's normal is the head's outward SDF gradient — so a card
   looks at the viewer from outside the head, and its width at each station is the
   wisp's spread there (twice the 95th percentile of the members' offsets across).
   Vertices, and then any triangle whose sampled interior comes within 1 mm of the
   scalp, are pushed outside :meth:`struct2hair.head.Head.signed_distance`.
3. **Texture atlas.**  One RGBA image of ``n_tiles`` vertical tiles; tile *j* is baked
   from the member strands of a large wisp, drawn in that card's own (across, along)
   coordinates, in the hair colour with a little per-strand variation; alpha is the
   strands' coverage.  Card *k* uses tile ``k % n_tiles``; ``v`` runs from 0 at the
   root to 1 at the tip, ``u`` across the tile.
4. **Levels of detail.**  Each level (default 400 / 150 / 60 cards) is clustered
   afresh, with fewer segments along the card as the count drops.

:func:`cards_to_glb` writes them as one ``.glb`` (LOD 0 node with ``MSFT_lod`` pointing
at the coarser nodes, an alpha-tested double-sided PBR material with the atlas
embedded as PNG, triangle and texture budgets in ``asset.extras``);
:func:`render_cards` draws them, alpha-tested and z-buffered with the head, for
previews and the coverage test against the strands' render.

References
----------
Thesis §5 (the reconstruction these cards approximate).  Hair cards as a real-time
representation: E. Jimenez et al., "Hair cards in games" (SIGGRAPH 2016 course
"Physically based shading in theory and practice"); K. Ward et al., "A survey on hair
modeling: styling, simulation, and rendering", IEEE TVCG 13(2), 2007 (strips, §4.1).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np

from .errors import InputError
from .formats.color import color_to_hex, linear_to_srgb, parse_color, srgb_to_linear
from .formats.glb import GlbBuilder
from .strands import Strands
from .vectors import unitize

#: Shorter directions (metres per station, or m² cross products) count as degenerate: the
#: card frames' rule since they were written, kept so that the cards do not change.
_DEGENERATE = 1e-9

__all__ = [
    "CardLevel",
    "HairCards",
    "DEFAULT_LOD_CARDS",
    "build_cards",
    "cards_to_glb",
    "write_cards",
    "render_cards",
    "card_coverage",
]

#: Cards per level of detail, finest first.
DEFAULT_LOD_CARDS = (400, 150, 60)
_DEFAULT_SRGB = (0.36, 0.24, 0.15)  # struct2hair.render.DEFAULT_HAIR_RGB
_SEGMENTS = (12, 8, 6)  # quads along a card, per level (finest first)
_MIN_WIDTH, _MAX_WIDTH = 5e-3, 5e-2  # metres
_CLEARANCE = 1e-3  # metres between a card and the scalp
_ALPHA_CUTOFF = 0.35


@dataclass
class CardLevel:
    """One level of detail: the triangles of its cards.

    Attributes
    ----------
    vertices : ndarray (V, 3) float32
        Metres, head frame.
    normals : ndarray (V, 3) float32
        Unit, pointing away from the head.
    uvs : ndarray (V, 2) float32
        Texture coordinates in [0, 1]: ``v`` 0 at the root, 1 at the tip.
    faces : ndarray (F, 3) uint32
    n_cards : int
    card_of_face : ndarray (F,) int
        Card of each triangle.
    """

    vertices: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    n_cards: int
    card_of_face: np.ndarray = field(repr=False)

    @property
    def n_triangles(self) -> int:
        return int(self.faces.shape[0])


@dataclass
class HairCards:
    """Hair cards at several levels of detail and their texture atlas.

    Attributes
    ----------
    levels : list of CardLevel
        Finest first.
    texture : ndarray (H, W, 4) uint8
        RGBA atlas, sRGB colour, straight (not premultiplied) alpha.
    color : tuple of 3 float
        sRGB hair colour the atlas was baked in.
    n_tiles : int
        Vertical tiles in the atlas.
    """

    levels: list[CardLevel]
    texture: np.ndarray
    color: tuple[float, float, float]
    n_tiles: int

    def budgets(self) -> dict:
        """Triangle and texture budgets (what ``asset.extras`` and the job view report)."""
        h, w = self.texture.shape[:2]
        return {
            "lods": [{"cards": lv.n_cards, "triangles": lv.n_triangles,
                      "vertices": int(lv.vertices.shape[0])} for lv in self.levels],
            "texture": {"width": int(w), "height": int(h), "channels": 4, "tiles": self.n_tiles,
                        "bytes_uncompressed": int(w * h * 4)},
            "hair_color": color_to_hex(self.color),
        }


# ====================================================================== building
def _check_inputs(strands, head, lod_cards, texture_size, n_tiles):
    if not isinstance(strands, Strands) or strands.dim != 3:
        raise InputError("hair cards need 3-D Strands")
    if strands.n_strands < 2:
        raise InputError(f"hair cards need at least 2 strands, got {strands.n_strands}")
    if not hasattr(head, "signed_distance") or not hasattr(head, "push_outside"):
        raise InputError("hair cards need a Head (its signed distance keeps the cards "
                         "outside it), e.g. struct2hair.head.standard_head()")
    cards = [int(n) for n in lod_cards]
    if not cards or min(cards) < 1 or any(np.diff(cards) >= 0):
        raise InputError(f"cards per level must be positive and decreasing, got {lod_cards}")
    if not 64 <= int(texture_size) <= 4096:
        raise InputError(f"texture_size must be 64..4096 pixels, got {texture_size}")
    if not 1 <= int(n_tiles) <= 32:
        raise InputError(f"n_tiles must be 1..32, got {n_tiles}")
    return cards


def _stations(strands: Strands, m: int) -> np.ndarray:
    """(S, m, 3) points at m evenly spaced fractions of each strand's point index (linear
    interpolation; reconstructions have evenly spaced points, so this is by length)."""
    counts = strands.counts
    t = np.linspace(0.0, 1.0, m)[None] * (counts[:, None] - 1)
    lo = np.minimum(np.floor(t).astype(np.int64), np.maximum(counts[:, None] - 2, 0))
    frac = (t - lo)[..., None]
    base = strands.offsets[:-1, None] + lo
    hi = np.minimum(base + 1, strands.offsets[1:, None] - 1)
    return strands.points[base] * (1 - frac) + strands.points[hi] * frac


def _features(samples: np.ndarray) -> np.ndarray:
    """Clustering features: 8 stations per strand, the root counted twice."""
    return np.concatenate([samples[:, :1] * 2.0, samples[:, 1:]], axis=1).reshape(
        samples.shape[0], -1)


def _cluster_levels(strands: Strands, cards: list[int], seed: int) -> list[np.ndarray]:
    """Wisp labels of every strand for every level.  The finest level is mini-batch
    k-means on the strands; each coarser level clusters the finer level's centroids
    (weighted by their sizes), so wisps nest across levels and cost little."""
    from sklearn.cluster import KMeans, MiniBatchKMeans

    features = _features(_stations(strands, 8))
    n = min(cards[0], strands.n_strands)
    # Random initial centres: k-means++ costs more than the whole fit here, and the
    # strands are dense and even, so random seeds already cover the scalp.
    model = MiniBatchKMeans(n_clusters=n, random_state=seed, n_init=1, batch_size=2048,
                            max_iter=20, init="random")
    labels = np.unique(model.fit_predict(features), return_inverse=True)[1]
    levels = [labels]
    for n in cards[1:]:
        k = int(labels.max()) + 1
        sizes = np.bincount(labels, minlength=k).astype(np.float64)
        centroids = np.zeros((k, features.shape[1]))
        np.add.at(centroids, labels, features)
        centroids /= sizes[:, None]
        coarse = KMeans(n_clusters=min(n, k), random_state=seed, n_init=1).fit_predict(
            centroids, sample_weight=sizes)
        labels = np.unique(coarse[labels], return_inverse=True)[1]
        levels.append(labels)
    return levels


def _ribbon_frames(centre: np.ndarray, head) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangent, outward normal and across direction at every station of every wisp.

    ``centre`` (K, M, 3).  The outward direction is the head SDF gradient, made
    perpendicular to the tangent; across = tangent × outward.
    """
    k, m, _ = centre.shape
    tangent = np.gradient(centre, axis=1)
    tangent = unitize(tangent, fallback=[0.0, -1.0, 0.0], threshold=_DEGENERATE)
    outward = head.sdf_gradient(centre.reshape(-1, 3)).reshape(k, m, 3)
    outward = outward - (outward * tangent).sum(-1, keepdims=True) * tangent
    # A strand leaving the scalp straight along the normal has no outward left: use +Z.
    outward = unitize(outward, fallback=[0.0, 0.0, 1.0], threshold=_DEGENERATE)
    across = unitize(np.cross(tangent, outward), fallback=[1.0, 0.0, 0.0],
                     threshold=_DEGENERATE)
    return tangent, outward, across


def _wisps(strands: Strands, labels: np.ndarray, n_stations: int):
    """Centre strands (K, M, 3), members resampled (S, M, 3) and wisp sizes (K,)."""
    members = _stations(strands, n_stations)
    n = int(labels.max()) + 1
    sizes = np.bincount(labels, minlength=n)
    centre = np.zeros((n, n_stations, 3))
    np.add.at(centre, labels, members)
    centre /= sizes[:, None, None]
    return centre, members, sizes


def _widths(centre, members, labels, across) -> np.ndarray:
    """Card width (K, M): twice the 95th percentile of the members' offsets across."""
    offsets = np.abs(((members - centre[labels]) * across[labels]).sum(-1))  # (S, M)
    k, m = centre.shape[:2]
    widths = np.zeros((k, m))
    order = np.argsort(labels, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=k))])
    for c in range(k):
        rows = offsets[order[bounds[c]:bounds[c + 1]]]
        widths[c] = 2.0 * np.percentile(rows, 95, axis=0)
    widths = np.clip(widths + _MIN_WIDTH, _MIN_WIDTH, _MAX_WIDTH)
    # Smooth along the card (a jagged outline reads as noise at a distance).
    padded = np.pad(widths, ((0, 0), (1, 1)), mode="edge")
    return (padded[:, :-2] + 2 * padded[:, 1:-1] + padded[:, 2:]) / 4


def _sample_triangles(tri: np.ndarray) -> np.ndarray:
    """(F, 7, 3) points on each triangle: corners, edge midpoints and centroid."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    return np.stack([a, b, c, (a + b) / 2, (b + c) / 2, (c + a) / 2, (a + b + c) / 3], axis=1)


def _clear_head(vertices: np.ndarray, faces: np.ndarray, head) -> np.ndarray:
    """Push vertices of triangles whose samples come within half the clearance of the
    head out along the SDF gradient until every sample is outside."""
    v = head.push_outside(vertices, margin=_CLEARANCE)
    for _ in range(8):
        samples = _sample_triangles(v[faces]).reshape(-1, 3)
        depth = head.signed_distance(samples).reshape(len(faces), -1).min(axis=1)
        close = depth < _CLEARANCE / 2
        if not close.any():
            break
        deficit = np.zeros(len(v))
        np.maximum.at(deficit, faces[close].ravel(), np.repeat(_CLEARANCE - depth[close], 3))
        moving = deficit > 0
        v[moving] += head.sdf_gradient(v[moving]) * deficit[moving, None]
    return v


def _level(strands, head, labels, n_segments, n_tiles):
    m = n_segments + 1
    centre, members, sizes = _wisps(strands, labels, m)
    centre = head.push_outside(centre.reshape(-1, 3), margin=_CLEARANCE).reshape(centre.shape)
    tangent, outward, across = _ribbon_frames(centre, head)
    widths = _widths(centre, members, labels, across)
    k = centre.shape[0]
    half = across * widths[..., None] / 2
    # Vertex 2i is the left edge of station i, 2i + 1 the right edge.
    vertices = np.stack([centre - half, centre + half], axis=2).reshape(k, 2 * m, 3)
    normals = np.repeat(outward, 2, axis=1)
    tile = np.arange(k) % n_tiles
    inset = 0.5 / 64  # keep bilinear taps inside the tile
    u0 = (tile + inset) / n_tiles
    u1 = (tile + 1 - inset) / n_tiles
    v = np.linspace(0.0, 1.0, m)
    uvs = np.empty((k, m, 2, 2))
    uvs[:, :, 0, 0], uvs[:, :, 1, 0] = u0[:, None], u1[:, None]
    uvs[:, :, :, 1] = v[None, :, None]
    i = np.arange(n_segments)
    # Two triangles per quad, wound so that their normal is the outward direction
    # (left × along points out because across = tangent × outward).
    quad = np.stack([2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 1, 2 * i + 3, 2 * i + 2],
                    axis=1).reshape(-1, 3)
    faces = (quad[None] + (2 * m * np.arange(k))[:, None, None]).reshape(-1, 3)
    flat_v = vertices.reshape(-1, 3)
    tri = flat_v[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if (face_n * normals.reshape(-1, 3)[faces[:, 0]]).sum(-1).mean() < 0:
        faces = faces[:, ::-1]
    flat_v = _clear_head(flat_v, faces, head)
    level = CardLevel(
        vertices=flat_v.astype(np.float32),
        normals=normals.reshape(-1, 3).astype(np.float32),
        uvs=np.clip(uvs.reshape(-1, 2), 0.0, 1.0).astype(np.float32),
        faces=faces.astype(np.uint32), n_cards=int(k),
        card_of_face=np.repeat(np.arange(k), 2 * n_segments))
    frames = dict(centre=centre, across=across, widths=widths, labels=labels, sizes=sizes)
    return level, frames


def _bake_atlas(strands, frames, color, n_tiles, size, seed) -> np.ndarray:
    """RGBA atlas: tile j drawn from the member strands of the j-th largest wisp, in
    that card's (across, along) coordinates; alpha is their anti-aliased coverage."""
    rng = np.random.default_rng(seed)
    ss = 2  # supersampling of the baking canvas
    line = ss * max(1, round(size / 256))  # strand width: 1 px per 256 px of atlas
    tile_w, height = size // n_tiles, size
    canvas_w, canvas_h = tile_w * ss, height * ss
    alpha = np.zeros((canvas_h, canvas_w * n_tiles), np.float32)
    shade = np.zeros_like(alpha)
    centre, across, widths, labels = (frames[k] for k in ("centre", "across", "widths",
                                                           "labels"))
    m = centre.shape[1]
    fine = 64
    samples = _stations(strands, fine)
    s_fine = np.linspace(0, 1, fine)
    s_card = np.linspace(0, 1, m)
    big = np.argsort(-frames["sizes"], kind="stable")
    for j in range(n_tiles):
        wisp = big[j % len(big)]
        members = np.flatnonzero(labels == wisp)
        c = np.stack([np.interp(s_fine, s_card, centre[wisp, :, d]) for d in range(3)], 1)
        a = np.stack([np.interp(s_fine, s_card, across[wisp, :, d]) for d in range(3)], 1)
        w = np.interp(s_fine, s_card, widths[wisp])
        u = 0.5 + ((samples[members] - c[None]) * a[None]).sum(-1) / w[None]  # (n, fine)
        # Members spread over less than the card: repeat them across so the tile fills.
        copies = max(2, int(np.ceil(64 / max(len(members), 1))))
        tile_alpha = np.zeros((canvas_h, canvas_w), np.float32)
        tile_shade = np.zeros_like(tile_alpha)
        y = s_fine * (height - 1) * ss
        for copy in range(copies):
            shift = rng.uniform(-0.45, 0.45) if copy else 0.0
            for row in u:
                brightness = float(np.clip(rng.normal(1.0, 0.12), 0.6, 1.4))
                x = np.clip(row + shift, 0.02, 0.98) * (canvas_w - 1)
                pts = np.round(np.stack([x, y], 1) * 4).astype(np.int32)[:, None]
                # Anti-aliased coverage in one canvas, brightness × coverage in the other.
                cv2.polylines(tile_alpha, [pts], False, 1.0, thickness=line,
                              lineType=cv2.LINE_AA, shift=2)
                cv2.polylines(tile_shade, [pts], False, brightness, thickness=line,
                              lineType=cv2.LINE_AA, shift=2)
        alpha[:, j * canvas_w:(j + 1) * canvas_w] = tile_alpha
        shade[:, j * canvas_w:(j + 1) * canvas_w] = tile_shade
    alpha = cv2.resize(alpha, (size // n_tiles * n_tiles, size), interpolation=cv2.INTER_AREA)
    shade = cv2.resize(shade, alpha.shape[::-1], interpolation=cv2.INTER_AREA)
    v = np.linspace(0, 1, size)[:, None]
    alpha *= np.clip((1.0 - v) / 0.08, 0, 1)  # thin out at the very tips
    base = srgb_to_linear(color)
    root_dark = 0.7 + 0.3 * np.sqrt(v)  # a little darker at the roots, as in the renders
    safe = np.where(alpha > 1e-3, shade / np.maximum(alpha, 1e-3), 1.0)
    linear = base[None, None] * np.clip(safe, 0.6, 1.4)[..., None] * root_dark[..., None]
    rgba = np.empty((size, alpha.shape[1], 4), np.uint8)
    rgba[..., :3] = np.rint(linear_to_srgb(linear) * 255)
    rgba[..., 3] = np.rint(np.clip(alpha, 0, 1) * 255)
    if rgba.shape[1] != size:  # tiles that do not divide the size: pad transparent
        pad = np.zeros((size, size - rgba.shape[1], 4), np.uint8)
        pad[..., :3] = rgba[:, -1:, :3]
        rgba = np.concatenate([rgba, pad], axis=1)
    return rgba


def build_cards(strands: Strands, head, *, lod_cards=DEFAULT_LOD_CARDS, color=None,
                texture_size: int = 512, n_tiles: int = 8, seed: int = 0) -> HairCards:
    """Hair cards for ``strands`` at several levels of detail (see the module docstring).

    Parameters
    ----------
    strands : Strands
        3-D strands in the head frame, metres (a reconstruction).
    head : Head
        The head they grow from (its signed distance keeps the cards outside it).
    lod_cards : sequence of int, optional
        Cards per level, strictly decreasing (default 400, 150, 60).
    color : str or sequence of 3 floats, optional
        sRGB hair colour of the texture (default: the renders' brown).
    texture_size : int, optional
        Atlas height and width, pixels.
    n_tiles : int, optional
        Strand-pattern tiles across the atlas.
    seed : int, optional
        Seed of the clustering and of the baking's variation.

    Returns
    -------
    HairCards

    Raises
    ------
    InputError
        On fewer than 2 strands, no Head, increasing card counts or a bad colour.
    """
    cards = _check_inputs(strands, head, lod_cards, texture_size, n_tiles)
    rgb = parse_color(color) or _DEFAULT_SRGB
    levels, first_frames = [], None
    for i, labels in enumerate(_cluster_levels(strands, cards, seed)):
        segments = _SEGMENTS[min(i, len(_SEGMENTS) - 1)]
        level, frames = _level(strands, head, labels, segments, int(n_tiles))
        levels.append(level)
        first_frames = first_frames or frames
    texture = _bake_atlas(strands, first_frames, rgb, int(n_tiles), int(texture_size), seed)
    return HairCards(levels=levels, texture=texture, color=tuple(rgb), n_tiles=int(n_tiles))


# ====================================================================== glTF
def _png(rgba: np.ndarray) -> bytes:
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(out, format="PNG", optimize=True)
    return out.getvalue()


def cards_to_glb(cards: HairCards, *, head=None, alpha_mode: str = "MASK") -> bytes:
    """The cards as one binary glTF: LOD 0 node with ``MSFT_lod`` naming the coarser ones.

    Each level is a mesh of TRIANGLES with ``POSITION``, ``NORMAL``, ``TEXCOORD_0`` and
    ``uint16`` indices, sharing one double-sided PBR material whose
    ``baseColorTexture`` is the embedded PNG atlas; ``alpha_mode`` ``"MASK"``
    (alpha-tested, cutoff 0.35: no sorting needed) or ``"BLEND"``.  Engines without
    ``MSFT_lod`` show LOD 0; the coarser levels are nodes outside the scene, which
    loaders still parse (three.js: ``parser.getDependency('node', i)``).  Budgets
    (cards, triangles, vertices per level; texture size) are in ``asset.extras``.

    Parameters
    ----------
    cards : HairCards
    head : Head or (vertices, faces), optional
        Head mesh to include (its own node in the scene).
    alpha_mode : {"MASK", "BLEND"}, optional
    """
    from .formats import head_arrays
    from .formats.glb import _add_head

    if alpha_mode not in ("MASK", "BLEND"):
        raise InputError(f"alpha_mode must be 'MASK' or 'BLEND', got {alpha_mode!r}")
    budgets = cards.budgets()
    builder = GlbBuilder({"unit": "metre", "up": "+Y", "hair_cards": budgets,
                          "hair_color": budgets["hair_color"]})
    texture = builder.image_png(_png(cards.texture), "hair_cards_atlas")
    material = {"name": "hair_cards", "doubleSided": True, "alphaMode": alpha_mode,
                "pbrMetallicRoughness": {"baseColorTexture": {"index": texture},
                                         "metallicFactor": 0.0, "roughnessFactor": 0.7}}
    if alpha_mode == "MASK":
        material["alphaCutoff"] = _ALPHA_CUTOFF
    material_index = builder.material(material)
    nodes = []
    for i, level in enumerate(cards.levels):
        if level.vertices.shape[0] >= 65535:
            raise InputError(f"LOD {i} has {level.vertices.shape[0]} vertices; at most 65,534")
        attributes = {
            "POSITION": builder.accessor(level.vertices.astype("<f4"), "VEC3", bounds=True),
            "NORMAL": builder.accessor(level.normals.astype("<f4"), "VEC3"),
            "TEXCOORD_0": builder.accessor(level.uvs.astype("<f4"), "VEC2"),
        }
        indices = builder.accessor(level.faces.reshape(-1).astype("<u2"), "SCALAR",
                                   indices=True)
        mesh = builder.mesh(f"hair_cards_lod{i}", [
            {"attributes": attributes, "indices": indices, "mode": 4,
             "material": material_index}],
            extras={"cards": level.n_cards, "triangles": level.n_triangles})
        nodes.append((mesh, level))
    coarse = [builder.node(f"hair_cards_lod{i}", mesh=mesh, root=False)
              for i, (mesh, _) in enumerate(nodes) if i > 0]
    coverage = [0.5, 0.2, 0.05, 0.01][:len(cards.levels)]
    extensions = {"MSFT_lod": {"ids": coarse}} if coarse else None
    if coarse:
        builder.use_extension("MSFT_lod")
    builder.node("hair_cards_lod0", mesh=nodes[0][0], extensions=extensions,
                 extras={"MSFT_screencoverage": coverage} if coarse else None)
    head_mesh = head_arrays(head)
    if head_mesh is not None:
        _add_head(builder, head_mesh)
    return builder.to_bytes()


def write_cards(path, cards: HairCards, *, head=None, alpha_mode: str = "MASK") -> None:
    """Write :func:`cards_to_glb` to ``path`` (a ``.glb``)."""
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise InputError(f"hair cards are written as .glb, got {path.name!r}")
    path.write_bytes(cards_to_glb(cards, head=head, alpha_mode=alpha_mode))


# ====================================================================== rendering
@numba.njit(cache=True)
def _raster(tri_uv, tri_z, tri_tex, tri_shade, tri_color, textured, texture, height, width,
            cutoff, rgb, depth, card):  # pragma: no cover - compiled
    th, tw = texture.shape[0], texture.shape[1]
    for f in range(tri_uv.shape[0]):
        x0, y0 = tri_uv[f, 0, 0], tri_uv[f, 0, 1]
        x1, y1 = tri_uv[f, 1, 0], tri_uv[f, 1, 1]
        x2, y2 = tri_uv[f, 2, 0], tri_uv[f, 2, 1]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        lo_x = max(int(np.floor(min(x0, min(x1, x2)))), 0)
        hi_x = min(int(np.ceil(max(x0, max(x1, x2)))), width - 1)
        lo_y = max(int(np.floor(min(y0, min(y1, y2)))), 0)
        hi_y = min(int(np.ceil(max(y0, max(y1, y2)))), height - 1)
        for y in range(lo_y, hi_y + 1):
            for x in range(lo_x, hi_x + 1):
                px, py = x + 0.5, y + 0.5
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0 or w1 < 0 or w2 < 0:
                    continue
                z = w0 * tri_z[f, 0] + w1 * tri_z[f, 1] + w2 * tri_z[f, 2]
                if z <= depth[y, x]:
                    continue
                if textured[f]:
                    u = w0 * tri_tex[f, 0, 0] + w1 * tri_tex[f, 1, 0] + w2 * tri_tex[f, 2, 0]
                    v = w0 * tri_tex[f, 0, 1] + w1 * tri_tex[f, 1, 1] + w2 * tri_tex[f, 2, 1]
                    ti = min(max(int(v * th), 0), th - 1)
                    tj = min(max(int(u * tw), 0), tw - 1)
                    if texture[ti, tj, 3] < cutoff:
                        continue
                    for c in range(3):
                        rgb[y, x, c] = texture[ti, tj, c] * tri_shade[f]
                    card[y, x] = True
                else:
                    for c in range(3):
                        rgb[y, x, c] = tri_color[f, c] * tri_shade[f]
                    card[y, x] = False
                depth[y, x] = z


def render_cards(cards: HairCards, camera, size, *, lod: int = 0, head=None,
                 background=(240, 240, 240), alpha_test: bool = True):
    """Draw one level of the cards (alpha-tested texture, Lambert-lit) over the head.

    Parameters
    ----------
    cards : HairCards
    camera : ndarray (2, 4) or object with attribute ``P``
        Affine camera, head metres to pixels (e.g. from
        :func:`struct2hair.render.standard_views`).
    size : int or (int, int)
        Image size in pixels.
    lod : int, optional
        Level to draw.
    head : Head or (vertices, faces), optional
        Drawn z-buffered with the cards (it hides the cards behind it).
    background : sequence of 3 uint8, optional
    alpha_test : bool, optional
        Discard texels below the material's alpha cutoff (False: draw the quads opaque).

    Returns
    -------
    image : ndarray (H, W, 3) uint8
    mask : ndarray (H, W) bool
        Pixels where a card is the frontmost surface.
    """
    from .formats import head_arrays
    from .render import _parse_size, camera_matrix, project, view_direction

    height, width = _parse_size(size)
    if not 0 <= int(lod) < len(cards.levels):
        raise InputError(f"lod must be 0..{len(cards.levels) - 1}, got {lod}")
    level = cards.levels[int(lod)]
    P = camera_matrix(camera)
    light = view_direction(P) + np.array([0.3, 0.5, 0.0])
    light /= np.linalg.norm(light)
    parts = [(level.vertices.astype(np.float64), level.faces.astype(np.int64), level.uvs,
              level.normals.astype(np.float64))]
    mesh = head_arrays(head)
    if mesh is not None:
        hv, hf = mesh[0].astype(np.float64), mesh[1].astype(np.int64)
        parts.append((hv, hf, None, None))
    tri_uv, tri_z, tri_tex, shade, colors, textured = [], [], [], [], [], []
    for vertices, faces, uvs, _normals in parts:
        uv, z = project(vertices, P)
        tri_uv.append(uv[faces])
        tri_z.append(z[faces])
        corners = vertices[faces]
        face_n = unitize(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                         fallback=[0.0, 0.0, 1.0], threshold=_DEGENERATE)
        lit = np.abs(face_n @ light)
        if uvs is None:
            tri_tex.append(np.zeros((len(faces), 3, 2)))
            shade.append(0.35 + 0.65 * lit)
            colors.append(np.tile([219.0, 189.0, 168.0], (len(faces), 1)))
            textured.append(np.zeros(len(faces), bool))
        else:
            tri_tex.append(uvs[faces].astype(np.float64))
            shade.append(0.45 + 0.55 * lit)
            colors.append(np.zeros((len(faces), 3)))
            textured.append(np.ones(len(faces), bool))
    rgb = np.empty((height, width, 3), np.float64)
    rgb[:] = np.asarray(background, np.float64)
    depth = np.full((height, width), -np.inf)
    card = np.zeros((height, width), bool)
    texture = cards.texture.astype(np.float64)
    if not alpha_test:
        texture = texture.copy()
        texture[..., 3] = 255.0
    _raster(np.concatenate(tri_uv), np.concatenate(tri_z), np.concatenate(tri_tex),
            np.concatenate(shade), np.concatenate(colors), np.concatenate(textured), texture,
            height, width, _ALPHA_CUTOFF * 255.0, rgb, depth, card)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), card


def card_coverage(cards: HairCards, strands: Strands, head, *, lod: int = 0,
                  size: int = 256, view: str = "front") -> float:
    """IoU of the cards' silhouette and the strands' in one standard view.

    Both are drawn with the head hiding what is behind it: the strands by
    :func:`struct2hair.render.render_ground_truth` (its exact hair mask), the cards by
    :func:`render_cards` with the alpha test.

    Returns
    -------
    float
        Intersection over union of the two hair masks, in [0, 1].
    """
    from .formats import head_arrays
    from .render import render_ground_truth, standard_views

    head_v = head_arrays(head)[0]
    bounds = np.concatenate([strands.points, head_v, cards.levels[lod].vertices])
    P = standard_views(bounds.astype(np.float64), size)[view]
    hair = render_ground_truth(strands, P, size, head=head, line_width=2.0).mask
    _, mask = render_cards(cards, P, size, lod=lod, head=head)
    union = np.logical_or(hair, mask).sum()
    return float(np.logical_and(hair, mask).sum() / union) if union else 1.0
