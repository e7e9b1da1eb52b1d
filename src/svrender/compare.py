"""Side by side against the ray-cast reference: exact volumes vs shadow maps (``svkit compare``).

Why this exists: the seed's claim — shadow volumes are sharp, shadow maps are jagged and need a bias tuned
per scene — becomes a measurement. Every technique's light-0 mask is compared with the same ground truth
(``svrender.verify.ground_truth``: primary rays through the pixel centres, shadow rays to the light) by
``svrender.verify.compare``: wrong pixels *outside* the 1-px boundary band (no excuse: a technique that is
exact must have none) and *inside* it (where a pixel's 3×3 neighbourhood straddles a shadow or depth edge),
plus the frame time (median wall time of ``repeats`` frames after a warm-up; the mask pass of the shadow
map is not counted, as the fill pass of the volumes is not).

The contact sheet shows, per technique, its image above its error map: the reference's classes in grey
(light: lit, dark: shadowed, darker: facing away, black: background), **red** where the technique shadows a
lit pixel (wrong-shadowed: acne, blocky edges), **blue** where it lights a shadowed one (wrong-lit: light
leaking under a too-large bias, missed thin casters); paler tints of both inside the boundary band.

``render_technique`` is the one dispatcher from a technique name to a frame (also used by ``svkit
render``), with ``mirror`` wrapping any of them in ``reflection.render_mirrored``.
"""

import io
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from svgeom.errors import BadInput

from . import reflection, techniques
from . import shadowmap as sm
from .camera import Camera, camera_rays
from .passes import AMBIENT, BACKGROUND
from .renderer import Renderer, light_color
from .verify import AWAY, LIT, MISS, SHADOWED, compare, ground_truth

DEFAULT_SIZES = (512, 1024, 2048)
DEFAULT_PCF = (1, 3, 5)
#: The shader's palette and the renderer's ambient/background, for the ray-cast reference image.
#: DejaVu Sans 2.37 (Debian fonts-dejavu-core; Bitstream Vera licence, DejaVu changes public domain, in
#: fonts/DejaVuSans-LICENSE.txt): shipped, so captions (with ² and ×) look the same on every machine.
FONT = Path(__file__).with_name("fonts") / "DejaVuSans.ttf"
PALETTE = np.array([(0.80, 0.78, 0.74), (0.85, 0.55, 0.35), (0.45, 0.62, 0.85), (0.55, 0.78, 0.50),
                    (0.82, 0.70, 0.40), (0.70, 0.55, 0.80)])
WRONG_SHADOWED, WRONG_LIT = (230, 40, 40), (40, 110, 255)
WRONG_SHADOWED_BAND, WRONG_LIT_BAND = (240, 160, 160), (160, 190, 255)


def render_technique(renderer: Renderer, camera: Camera, technique: str = "volumes", *, lights=None, mirror=None,
                     mirror_opacity: float | None = None, **options):
    """One frame of ``technique`` (a name in ``techniques.TECHNIQUES``, with its ``options``) on
    ``renderer``, with a planar mirror if ``mirror`` is a plane."""
    helper = techniques.build(renderer, technique, options)

    def draw(cam, clip):
        return helper.render(cam, lights, clip)

    try:
        if mirror is None:
            return draw(camera, None)
        opacity = reflection.DEFAULT_OPACITY if mirror_opacity is None else mirror_opacity
        return reflection.render_mirrored(renderer, draw, camera, mirror, opacity)
    finally:
        helper.release()


def reference_image(bake, camera: Camera, truth) -> np.ndarray:
    """(H, W, 3) uint8: the ray-cast reference, shaded as the renderer's lit pass shades (ambient
    everywhere; diffuse and the same Blinn specular from light ``truth.light_index``, in its colour and
    cone, where the shadow ray is clear), so that reference and renders differ by shadows only."""
    vertices = np.asarray(bake.vertices, np.float64)
    faces = np.asarray(bake.faces, np.int64)
    light = bake.volumes[truth.light_index].light
    _, directions = camera_rays(camera)
    _, _, forward = camera.basis()
    face = truth.face.reshape(-1)
    hit = face >= 0
    along = directions @ forward
    points = camera.eye + directions * (np.where(hit, truth.depth.reshape(-1), 0.0) / along)[:, None]
    safe = np.where(hit, face, 0)
    a, b, c = (vertices[faces[safe, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    normal *= np.where(np.einsum("ij,ij->i", normal, directions) > 0, -1.0, 1.0)[:, None]
    to_light = light.toward(points)
    to_light /= np.maximum(np.linalg.norm(to_light, axis=1, keepdims=True), 1e-300)
    lit = (truth.classes.reshape(-1) == LIT) * light.cone_factor(points)
    diffuse = np.clip(np.einsum("ij,ij->i", normal, to_light), 0, 1)
    view = camera.eye - points
    view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-300)
    half = to_light + view
    half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-300)
    specular = np.where(diffuse > 0, np.clip(np.einsum("ij,ij->i", normal, half), 0, 1) ** 48, 0.0)
    albedo = PALETTE[np.asarray(bake.object_ids)[safe] % len(PALETTE)]
    colour = albedo * np.array(AMBIENT) + lit[:, None] * np.array(light_color(0, 1)) * (
        albedo * diffuse[:, None] + 0.3 * specular[:, None])
    colour = np.where(hit[:, None], colour, np.array(BACKGROUND))
    return (np.clip(colour, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(camera.height, camera.width, 3)


def error_map(mask: np.ndarray, truth) -> np.ndarray:
    """(H, W, 3) uint8: the reference classes in grey, wrong-shadowed red, wrong-lit blue (pale in band)."""
    classes, band = truth.classes, truth.band
    grey = np.select([classes == LIT, classes == SHADOWED, classes == AWAY], [170, 85, 55], 20).astype(np.uint8)
    out = np.repeat(grey[:, :, None], 3, axis=2)
    wrong_shadowed = (classes == LIT) & (mask == 1)
    wrong_lit = (classes == SHADOWED) & (mask == 0)
    for select, colour in ((wrong_shadowed & ~band, WRONG_SHADOWED), (wrong_lit & ~band, WRONG_LIT),
                           (wrong_shadowed & band, WRONG_SHADOWED_BAND), (wrong_lit & band, WRONG_LIT_BAND)):
        out[select] = colour
    extra = (classes == MISS) & (mask != 255) & ~band
    out[extra] = (255, 200, 0)
    return out


def _timed_frames(run, repeats: int):
    """(last result, median wall ms of ``repeats`` frames after one warm-up frame)."""
    result = run()
    times = []
    for _ in range(max(1, repeats)):
        result = run()
        times.append(result.stats.frame.wall_ms)
    return result, float(np.median(times))


def run_compare(bake, camera: Camera, sizes=DEFAULT_SIZES, pcf=DEFAULT_PCF, bias: float | None = None,
                slope_bias: float | None = None, method: str = "auto", backend: str = "stencil",
                light: int = 0, repeats: int = 3, depth: str = "auto") -> dict:
    """Render volumes and every shadow-map size × PCF kernel for light ``light``; compare each with the
    ray-cast reference (``depth``: the volumes' depth mode, ``renderer.DEPTH_MODES``). Returns
    ``{"rows": [...], "images": {label: (image, error_map)}, ...}``."""
    if not bake.volumes:
        raise BadInput("bake has no lights")
    if not 0 <= light < len(bake.volumes):
        raise BadInput(f"light index {light} out of range (the bake has {len(bake.volumes)} lights)")
    for size in sizes:
        sm.check_settings(size, 0.0, 0.0, 1)
    for kernel in pcf:
        sm.check_settings(sm.DEFAULT_SIZE, 0.0, 0.0, kernel)
    settings = {"bias": sm.DEFAULT_BIAS if bias is None else float(bias),
                "slope_bias": sm.DEFAULT_SLOPE_BIAS if slope_bias is None else float(slope_bias)}
    started = time.perf_counter()
    truth = ground_truth(bake, camera, light)
    truth_s = time.perf_counter() - started
    rows, images = [], {"reference": (reference_image(bake, camera, truth), error_map(
        np.where(truth.classes == SHADOWED, 1, np.where(truth.classes == MISS, 255, 0)).astype(np.uint8), truth))}

    def record(label, technique, result, frame_ms, extra):
        report = compare(result.mask, truth)
        rows.append({"label": label, "technique": technique, **extra,
                     "wrong_outside_band": report["mismatches"], "wrong_in_band": report["band_disagreements"],
                     "wrong_shadowed": report["false_shadow"], "wrong_lit": report["false_light"],
                     "compared": report["compared"], "band": report["band"], "frame_ms": frame_ms})
        images[label] = (result.image, error_map(result.mask, truth))

    with Renderer(bake, depth) as renderer:
        result, ms = _timed_frames(lambda: renderer.render(camera, method, backend, [light], measure=False,
                                                           wrap_check=False), repeats)
        record("volumes", "volumes", result, ms, {"method": result.stats.lights[0].method})
        for size in sizes:
            for kernel in pcf:
                with sm.ShadowMapper(renderer, size, pcf=kernel, **settings) as mapper:
                    result, ms = _timed_frames(lambda: mapper.render(camera, [light]), repeats)
                record(f"shadowmap {size}² pcf {kernel}×{kernel}", "shadowmap", result, ms,
                       {"size": int(size), "pcf": int(kernel), "kind": result.stats.lights[0].kind,
                        **settings})
    return {"camera": {"eye": camera.eye.tolist(), "target": camera.target.tolist(), "up": camera.up.tolist(),
                       "fov": camera.fov, "size": [camera.width, camera.height], "near": camera.near},
            "light": light, "light_vector": [float(x) for x in bake.volumes[light].light.homogeneous],
            "ground_truth_s": truth_s, "gl": result.stats.gl,
            "classes": {"lit": int((truth.classes == LIT).sum()), "shadowed": int((truth.classes == SHADOWED).sum()),
                        "away": int((truth.classes == AWAY).sum()), "band": int(truth.band.sum())},
            "rows": rows, "images": images}


def contact_sheet(report: dict, columns: int = 4):
    """A PIL image: per technique (reference first) a label, its image and its error map below it."""
    labels = ["reference"] + [row["label"] for row in report["rows"]]
    by_label = {row["label"]: row for row in report["rows"]}
    h, w = report["images"]["reference"][0].shape[:2]
    size = max(13, min(22, w // 32))  # legible on 640-px tiles
    font, small = ImageFont.truetype(str(FONT), size), ImageFont.truetype(str(FONT), size - 2)
    text_h, pad = 2 * size + 10, 6
    columns = max(1, min(columns, len(labels)))
    rows = -(-len(labels) // columns)
    tile_w, tile_h = w + pad, 2 * h + text_h + pad
    sheet = Image.new("RGB", (columns * tile_w + pad, rows * tile_h + pad + size + 8), (12, 12, 14))
    draw = ImageDraw.Draw(sheet)
    for k, label in enumerate(labels):
        x, y = pad + (k % columns) * tile_w, pad + (k // columns) * tile_h
        image, errors = report["images"][label]
        sheet.paste(Image.fromarray(image), (x, y + text_h))
        sheet.paste(Image.fromarray(errors), (x, y + text_h + h))
        row = by_label.get(label)
        caption = label if row is None else (f"{label}: {row['wrong_outside_band']} wrong "
                                             f"(+{row['wrong_in_band']} in band), {row['frame_ms']:.1f} ms")
        draw.text((x, y + 2), caption, fill=(230, 230, 230), font=font)
        if row is None:
            draw.text((x, y + size + 5), "ray cast; error map = its classes", fill=(160, 160, 160), font=small)
    draw.text((pad, sheet.height - size - 6), "error maps: red = wrongly shadowed, blue = wrongly lit "
              "(pale: inside the 1-px boundary band)", fill=(200, 200, 200), font=small)
    return sheet


def labelled(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with ``text`` in a dark band along its top (``svkit render --label``)."""
    picture = Image.fromarray(image)
    size = max(11, min(24, picture.width // 40))
    font = ImageFont.truetype(str(FONT), size)
    draw = ImageDraw.Draw(picture, "RGBA")
    draw.rectangle((0, 0, picture.width, size + 8), fill=(0, 0, 0, 150))
    draw.text((6, 3), text, fill=(235, 235, 235), font=font)
    return np.asarray(picture)


def sheet_png(report: dict) -> bytes:
    buffer = io.BytesIO()
    contact_sheet(report).save(buffer, format="PNG")
    return buffer.getvalue()


def report_json(report: dict) -> dict:
    """The report without its images (what ``--json`` writes)."""
    return {key: value for key, value in report.items() if key != "images"}


def table(report: dict) -> str:
    """The measured table, as Markdown."""
    lines = ["| technique | wrong pixels outside band | wrong pixels in band | wrong-shadowed | wrong-lit "
             "| frame ms |", "|---|---:|---:|---:|---:|---:|"]
    for row in report["rows"]:
        label = row["label"] + (f" ({row['method']})" if row["technique"] == "volumes" else
                                f" ({row['kind']})")
        lines.append(f"| {label} | {row['wrong_outside_band']:,} | {row['wrong_in_band']:,} | "
                     f"{row['wrong_shadowed']:,} | {row['wrong_lit']:,} | {row['frame_ms']:.1f} |")
    return "\n".join(lines)
