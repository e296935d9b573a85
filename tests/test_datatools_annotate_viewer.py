"""What an annotator sees: the viewer draws the whole panorama and its mask, at Fit, across the seam, zoomed in.

A 2048x1024 panorama of 16x8 blocks, each a different saturated colour, and a
saved mask of 128 px cells offset from the blocks by 40 px (so a mask
drawn a cell or a tile off shows). In headless Chromium at two window sizes,
each view is screenshotted; a grid of 15x8 points spread over the visible
panorama is mapped to panorama coordinates through the viewer's own transform
(``viewerElementToImageCoordinates``) and the colour on screen must be the
block's colour there (the nearest palette colour identifies the block), the
mask overlay present exactly where the saved mask is (the screen with the
mask at full opacity against the screen with it at zero), at half strength
with the opacity slider at 50%.
"""

import shutil
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi")
playwright = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH (.ci/run installs Debian's package)", allow_module_level=True)

from pap_agent.datatools.annotate.fill import FillSegmenter  # noqa: E402
from pap_agent.datatools.annotate.server import BackgroundServer, create_app  # noqa: E402

W, H, BLOCK = 2048, 1024, 128
GRID = (15, 8)
AMBER = np.array([255, 190, 0])  # the mask tiles' colour (tiles.MaskPyramid)


def _palette(n: int, rng) -> np.ndarray:
    """``n`` colours at least 51 apart in some channel, none dark (the viewer's background) nor near the mask's amber."""
    levels = np.array([0, 51, 102, 153, 204, 255])
    pal = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    pal = pal[(pal.max(1) > 60) & (np.abs(pal - AMBER).max(1) > 90)]
    return pal[rng.permutation(len(pal))[:n]]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """``(url, panorama block ids (H, W), palette (n, 3), saved mask (H, W) bool)`` of a served one-sample dataset."""
    rng = np.random.default_rng(17)
    ids = np.arange((W // BLOCK) * (H // BLOCK)).reshape(H // BLOCK, W // BLOCK)
    palette = _palette(ids.size, rng)
    block_ids = np.kron(ids, np.ones((BLOCK, BLOCK), int))
    cells = rng.random(ids.shape) < 0.45
    cells[:, 0] = cells[:, -1] = [True, False] * (ids.shape[0] // 2)  # mask on both sides of the seam
    mask = np.roll(np.kron(cells, np.ones((BLOCK, BLOCK), bool)), (40, 40), (0, 1))  # cell edges away from the block edges and grid rows
    root = tmp_path_factory.mktemp("viewer") / "dataset"
    folder = root / "bedroom" / "blocks"
    (folder / "pattern").mkdir(parents=True)
    cv2.imwrite(str(folder / "blocks.png"), palette[block_ids].astype(np.uint8)[..., ::-1])
    cv2.imwrite(str(folder / "pattern" / "mask.png"), mask.astype(np.uint8) * 255)
    (folder / "pattern" / "affordance_question.txt").write_text("Where is the pattern?\n")
    app = create_app(root, segmenter=FillSegmenter(), user="viewer-test")
    with BackgroundServer(app) as url:
        yield f"{url}/?token={app.state.token}", block_ids, palette, mask


def _settle(page) -> np.ndarray:
    """The page's screenshot (h, w, 3) RGB once the view is at rest and every tile has blended in."""
    page.wait_for_function("() => window.app.ready()", timeout=60000)
    time.sleep(0.4)  # blendTime 0.1 s, and a frame or two
    page.wait_for_function("() => window.app.ready()", timeout=60000)
    png = page.screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)


def _set_mask_opacity(page, percent: int) -> None:
    page.evaluate(f"(() => {{ const o = document.querySelector('#opacity'); o.value = {percent}; o.dispatchEvent(new Event('input')); }})()")


def _sample_points(page):
    """Grid points over the visible panorama: page ``(x, y)`` and panorama ``(x, y)`` (x not wrapped) for each, and image px per screen px."""
    box = page.locator("#viewer").bounding_box()
    top = page.evaluate("window.app.S.image.imageToViewerElementCoordinates(new OpenSeadragon.Point(0, 0)).y")
    bottom = page.evaluate(f"window.app.S.image.imageToViewerElementCoordinates(new OpenSeadragon.Point(0, {H})).y")
    y0, y1 = max(0.0, top), min(box["height"], bottom)
    assert y1 - y0 > 100, (top, bottom, box)  # the panorama fills a band of the viewer at least
    xs = (np.arange(GRID[0]) + 0.5) / GRID[0] * box["width"]
    ys = y0 + (np.arange(GRID[1]) + 0.5) / GRID[1] * (y1 - y0)
    element = [(float(x), float(y)) for y in ys for x in xs]
    image = page.evaluate(
        "(pts) => pts.map(([x, y]) => { const p = window.app.S.image.viewerElementToImageCoordinates(new OpenSeadragon.Point(x + 0.5, y + 0.5)); return [p.x, p.y]; })",
        element,
    )
    scale = page.evaluate("(() => { const i = window.app.S.image; const a = i.viewerElementToImageCoordinates(new OpenSeadragon.Point(0, 0)), b = i.viewerElementToImageCoordinates(new OpenSeadragon.Point(100, 0)); return (b.x - a.x) / 100; })()")
    page_xy = [(int(box["x"] + x), int(box["y"] + y)) for x, y in element]
    return page_xy, np.array(image), scale


def _uniform(field: np.ndarray, x: float, y: float, r: float) -> bool:
    """``field`` (H, W) takes one value in the square of radius ``r`` around ``(x, y)`` (x wraps at the seam)."""
    cols = np.arange(int(np.floor(x - r)), int(np.ceil(x + r)) + 1) % W
    rows = np.clip(np.arange(int(np.floor(y - r)), int(np.ceil(y + r)) + 1), 0, H - 1)
    patch = field[np.ix_(rows, cols)]
    return bool((patch == patch.flat[0]).all())


def check_view(page, scene, label: str, shots) -> dict:
    """Compare the screen with the panorama and the overlay with the saved mask at every grid point.

    Returns the counts of points checked and wrong, and the first wrong ones: (screen point, panorama
    point, colour seen, colour expected) for the image, (screen point, panorama point, overlay
    difference, saved mask there) for the mask. Points near a block or mask edge are not checked.
    """
    _, block_ids, palette, mask = scene
    _set_mask_opacity(page, 0)
    plain = _settle(page)
    _set_mask_opacity(page, 50)
    half = _settle(page)
    _set_mask_opacity(page, 100)
    overlaid = _settle(page)
    cv2.imwrite(str(shots / (label.replace(" ", "_").replace(",", "") + ".png")), overlaid[..., ::-1].astype(np.uint8))
    page_xy, image_xy, scale = _sample_points(page)
    r = 3 * scale + 4  # a 7x7 screen patch, plus the tiles' resampling
    wrong_image, wrong_mask, checked_image, checked_mask = [], [], 0, 0
    for (px, py), (ix, iy) in zip(page_xy, image_xy, strict=True):
        if not 0 <= iy < H:
            continue
        col, row = int(np.floor(ix)) % W, int(np.floor(iy))
        if _uniform(block_ids, ix, iy, r):
            checked_image += 1
            seen = plain[py - 2 : py + 3, px - 2 : px + 3].reshape(-1, 3).mean(0)
            got = int(np.abs(palette - seen).max(1).argmin())
            if got != block_ids[row, col] or np.abs(palette[got] - seen).max() > 25:
                wrong_image.append(((px, py), (round(ix), round(iy)), seen.round().tolist(), palette[block_ids[row, col]].tolist()))
        if _uniform(mask, ix, iy, r):
            checked_mask += 1
            seen = {k: v[py - 2 : py + 3, px - 2 : px + 3].reshape(-1, 3).mean(0) for k, v in (("plain", plain), ("half", half), ("full", overlaid))}
            diff = np.abs(seen["full"] - seen["plain"]).max()
            # The opacity slider at 50% halves the overlay's effect there (on the seam copy too).
            half_off = np.abs((seen["half"] - seen["plain"]) - (seen["full"] - seen["plain"]) / 2).max()
            if (diff > 15) != bool(mask[row, col]) or half_off > 8:
                wrong_mask.append(((px, py), (round(ix), round(iy)), round(float(diff), 1), round(float(half_off), 1), bool(mask[row, col])))
    n = len(page_xy)
    assert checked_image >= 0.6 * n and checked_mask >= 0.6 * n, (label, checked_image, checked_mask, n, )
    return dict(view=label, points=n, checked_image=checked_image, wrong_image=len(wrong_image), checked_mask=checked_mask, wrong_mask=len(wrong_mask),
                first_wrong_image=wrong_image[:3], first_wrong_mask=wrong_mask[:3])


def _view_x_range(page) -> tuple[float, float]:
    b = page.evaluate("(() => { const b = window.app.S.viewer.viewport.getBounds(true); return [b.x, b.x + b.width]; })()")
    return b[0] * W, b[1] * W


@pytest.mark.parametrize("window", [(1400, 820), (1900, 1000)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_viewer_draws_the_whole_panorama_and_its_mask(scene, window, tmp_path):
    url = scene[0]
    shots, counts = tmp_path, []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": window[0], "height": window[1]})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        page.click("#items li")
        page.wait_for_function("() => window.app && window.app.ready() && window.app.S.mask", timeout=60000)
        x0, x1 = _view_x_range(page)
        assert abs(x0) < 1 and abs(x1 - W) < 1, (x0, x1)  # opened at Fit: the whole panorama, nothing else
        counts.append(check_view(page, scene, "opened", shots))

        vp = "window.app.S.viewer.viewport"
        page.evaluate(f"{vp}.panBy(new OpenSeadragon.Point(0.5, 0))")  # the seam to the middle, dragging leftwards
        counts.append(check_view(page, scene, "seam in the middle", shots))
        x0, x1 = _view_x_range(page)
        assert x0 < W < x1, (x0, x1)
        page.evaluate(f"{vp}.panBy(new OpenSeadragon.Point(-1.0, 0))")  # back across the seam, the other way
        counts.append(check_view(page, scene, "left of the seam", shots))
        x0, x1 = _view_x_range(page)
        assert x0 < 0 < x1, (x0, x1)
        page.click("#home")
        counts.append(check_view(page, scene, "Fit", shots))

        # Zoomed in on the seam (8x, then all the way), and across it from the other side.
        page.evaluate(f"{vp}.zoomTo(8 * {vp}.getHomeZoom(), new OpenSeadragon.Point(1.0, 0.2), true); {vp}.panTo(new OpenSeadragon.Point(1.0, 0.2), true)")
        counts.append(check_view(page, scene, "8x on the seam", shots))
        page.evaluate(f"{vp}.zoomTo({vp}.getMaxZoom(), null, true); {vp}.panTo(new OpenSeadragon.Point(0.0, 0.3), true)")
        counts.append(check_view(page, scene, "deepest zoom on the seam", shots))
        page.evaluate(f"{vp}.panTo(new OpenSeadragon.Point(0.999, 0.12), true)")
        counts.append(check_view(page, scene, "deepest zoom, left of the seam", shots))
        page.evaluate(f"{vp}.zoomTo(2 * {vp}.getHomeZoom(), null, true); {vp}.panTo(new OpenSeadragon.Point(-0.3, 0.25), true)")
        counts.append(check_view(page, scene, "2x, one panorama width left", shots))
        page.click("#home")
        counts.append(check_view(page, scene, "Fit again", shots))
        browser.close()
    assert errors == []
    table = "\n".join(f"{c['view']:>32}: image {c['wrong_image']:3d} of {c['checked_image']:3d} points wrong, mask {c['wrong_mask']:3d} of {c['checked_mask']:3d} wrong" for c in counts)
    print(f"\n{window[0]}x{window[1]}\n{table}")
    wrong = [c for c in counts if c["wrong_image"] or c["wrong_mask"]]
    assert not wrong, table + "\n" + "\n".join(f"{c['view']}: image {c['first_wrong_image']} mask {c['first_wrong_mask']}" for c in wrong)


def test_no_line_along_mask_tile_edges(tmp_path):
    """Inside a mask that spans several tiles, the overlay is one colour at Fit and zoomed in: no line where tiles meet.

    The canvas drawer draws each tile a pixel larger than it is; for the semi-transparent mask that pixel was
    blended twice (a bright line along every tile edge), and each tile outlined its own piece of the mask.
    """
    root = tmp_path / "dataset"
    folder = root / "bedroom" / "plain"
    (folder / "big").mkdir(parents=True)
    cv2.imwrite(str(folder / "plain.png"), np.full((H, W, 3), 90, np.uint8))  # one grey: any change on screen is the overlay's
    mask = np.zeros((H, W), np.uint8)
    mask[160:900, 300:1800] = 255  # crosses tile edges at every level (tiles of 512 px at each level's scale)
    cv2.imwrite(str(folder / "big" / "mask.png"), mask)
    (folder / "big" / "affordance_question.txt").write_text("Where is it?\n")
    app = create_app(root, segmenter=FillSegmenter(), user="viewer-test")
    vp = "window.app.S.viewer.viewport"
    views = {
        "Fit": None,
        "3x on a tile corner": f"{vp}.zoomTo(3 * {vp}.getHomeZoom(), null, true); {vp}.panTo(new OpenSeadragon.Point(0.5, 0.25), true)",
        "deepest zoom on a tile corner": f"{vp}.zoomTo({vp}.getMaxZoom(), null, true); {vp}.panTo(new OpenSeadragon.Point(0.5, 0.25), true)",
        "1.3x, off the grid": f"{vp}.zoomTo(1.3 * {vp}.getHomeZoom(), null, true); {vp}.panTo(new OpenSeadragon.Point(0.4637, 0.2411), true)",
    }
    found = {}
    with BackgroundServer(app) as url, playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        page.goto(f"{url}/?token={app.state.token}")
        page.click("#items li")
        page.wait_for_function("() => window.app && window.app.ready() && window.app.S.mask", timeout=60000)
        for label, js in views.items():
            if js:
                page.evaluate(f"() => {{ {js}; }}")
            shot = _settle(page)
            cv2.imwrite(str(tmp_path / (label.replace(" ", "_") + ".png")), shot[..., ::-1].astype(np.uint8))
            # The part of the screen inside the mask, 6 image px and 4 screen px in from its edge (the outline).
            box = page.locator("#viewer").bounding_box()
            a = page.evaluate("() => window.app.imageToPage(306, 166)")
            b = page.evaluate("() => window.app.imageToPage(1794, 894)")
            x0, y0 = int(max(a["x"], box["x"]) + 4), int(max(a["y"], box["y"]) + 4)
            x1, y1 = int(min(b["x"], box["x"] + box["width"]) - 4), int(min(b["y"], box["y"] + box["height"]) - 4)
            assert x1 - x0 > 100 and y1 - y0 > 100, (label, x0, y0, x1, y1)
            inner = shot[y0:y1, x0:x1]
            ref = np.median(inner.reshape(-1, 3), 0)
            assert np.abs(ref - 90).max() > 30, (label, ref)  # the overlay is there
            off = np.abs(inner - ref).max(-1)
            found[label] = (int(off.max()), int((off > 6).sum()))
        browser.close()
    assert all(worst <= 6 for worst, _ in found.values()), found
