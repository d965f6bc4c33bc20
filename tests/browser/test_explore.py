"""`aurora explore`'s page in a real browser (issue 28): Debian's chromium driven by
playwright (never `playwright install`), the page opened from file://, real mouse events on
its canvases, the page's hooks (`window.explorer`) only to find where a member is drawn.

Run by .ci/run, which installs chromium and playwright. Without them every test fails and
says why (it must not pass unseen). The binary is $AURORA_BIN, else
$CARGO_TARGET_DIR/release/aurora; screenshots go to $AURORA_ARTEFACTS (else the test's
temporary directory)."""

import csv
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
# As this machine's notes say: no sandbox as root, and no background connections (the
# network is closed; chromium's attempts would show as errors).
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-sync",
         "--disable-background-networking", "--disable-component-update"]
ROOT = Path(__file__).resolve().parents[2]


def aurora_bin():
    if os.environ.get("AURORA_BIN"):
        return os.environ["AURORA_BIN"]
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return str(target / "release" / "aurora")


def aurora(*args):
    out = subprocess.run([aurora_bin(), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, f"aurora {args}: {out.stderr}"
    return out.stdout


def rows(path):
    with open(path) as f:
        return [{k: float(v) if v != "" else math.nan for k, v in r.items()} for r in csv.DictReader(f)]


def artefact(tmp_path, name):
    folder = Path(os.environ.get("AURORA_ARTEFACTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (.ci/run does, as root)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        pytest.fail(f"playwright is not installed ({e}): pip install playwright")
    if not Path(aurora_bin()).exists():
        pytest.fail(f"no aurora binary at {aurora_bin()}: cargo build --release, or set AURORA_BIN")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        yield b
        b.close()


class Page:
    """A page opened in the browser that fails the test on any console error."""

    def __init__(self, browser, html):
        self.page = browser.new_page(viewport={"width": 1400, "height": 1000})
        self.errors = []
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.on("console", lambda m: self.errors.append(f"console {m.type}: {m.text}")
                     if m.type in ("error", "warning") else None)
        self.page.goto(Path(html).resolve().as_uri())
        self.page.wait_for_function("window.explorer && window.explorer.ready")

    def __getattr__(self, name):
        return getattr(self.page, name)

    def pixels(self, view):
        """Each member's viewport pixel in `view`."""
        n = int(self.page.get_attribute(f"#{view}-scatter", "data-count"))
        return self.page.evaluate(f"Array.from({{length: {n}}}, (_, i) => explorer.pixelOf('{view}', i))")

    def close(self):
        assert self.errors == [], self.errors
        self.page.close()


def isolated(page, least=9.0):
    """A member drawn at least `least` pixels from every other in both views (so a click on it
    can only mean it), as near the middle of the list as there is one."""
    gt, latent = page.pixels("gt"), page.pixels("latent")
    n = len(gt)

    def alone(points, i):
        return all(math.dist(points[i], points[j]) >= least for j in range(n) if j != i)

    for i in sorted(range(n), key=lambda i: abs(i - n // 2)):
        if alone(gt, i) and alone(latent, i):
            return i
    pytest.fail("no member is drawn apart from the others in both views")


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A short incremental ballistic run: snapshots at 0, 3 and 6, archive.csv at 11."""
    dir = tmp_path_factory.mktemp("learned") / "run"
    aurora("run", "--variant", "incremental", "--generations", 12, "--offspring", 30,
           "--epochs", 20, "--set", "retrain_after=[3, 6]", "--out", dir, "--quiet",
           "--no-figures")
    aurora("explore", dir)
    return dir


def test_points_click_story_hover_and_slider(browser, learned, tmp_path):
    archive = rows(learned / "archive.csv")
    page = Page(browser, learned / "explore.html")
    # Every member is drawn, in both views.
    for view in ("gt", "latent"):
        assert int(page.get_attribute(f"#{view}-scatter", "data-count")) == len(archive)

    # A real click on a member's pixel in the ground-truth view tells its story.
    member = isolated(page)
    x, y = page.evaluate(f"explorer.pixelOf('gt', {member})")
    page.mouse.click(x, y)
    page.wait_for_selector(f"#trajectory-panel[data-id='{member}']")
    row = archive[member]

    def field(name):
        return json.loads(page.get_attribute(f"#trajectory-panel [data-field='{name}']", "data-value"))

    def same(shown, expected):
        assert shown == pytest.approx(expected, rel=1e-6, abs=1e-7)

    same(field("genes"), [row["g0"], row["g1"]])
    same(field("ground_truth"), [row["gt0"], row["gt1"]])
    same(field("descriptor"), [row["bd0"], row["bd1"]])
    same(field("curiosity"), row["curiosity"])
    panel = page.inner_text("#trajectory-panel")
    assert "model-6.json" in panel and "simulated again from the genes" in panel
    assert page.locator("#trajectory").is_visible()
    assert page.locator("#neighbours figure").count() == 6

    # The trajectory drawn is the encoder's input for those genes: `aurora encode` with the
    # model in force gives back the member's descriptor from archive.csv.
    trajectory = page.evaluate(f"explorer.trajectory({member})")
    assert len(trajectory) == 100
    given = tmp_path / "trajectory.csv"
    given.write_text(",".join(repr(v) for v in trajectory) + "\n")
    encoded = aurora("encode", "--model", learned / "model-6.json", "--input", given).splitlines()
    assert encoded[0] == "bd0,bd1"
    bd = [float(v) for v in encoded[1].split(",")]
    assert bd == pytest.approx([row["bd0"], row["bd1"]], rel=1e-3, abs=1e-3)

    # Hovering the member in the latent view highlights it in the ground-truth view: the
    # attribute, and the overlay's pixels drawn around its point there.
    lx, ly = page.evaluate(f"explorer.pixelOf('latent', {member})")
    page.mouse.move(lx, ly)
    assert page.get_attribute("#gt-scatter", "data-highlight") == str(member)
    assert page.get_attribute("#latent-scatter", "data-highlight") == str(member)
    ring = page.evaluate(f"""(() => {{
        const o = document.getElementById('gt-overlay'), r = o.getBoundingClientRect();
        const [x, y] = explorer.pixelOf('gt', {member});
        const d = window.devicePixelRatio;
        const px = o.getContext('2d').getImageData(Math.round((x - r.left + 6) * d), Math.round((y - r.top) * d), 1, 1).data;
        return px[3];
    }})()""")
    assert ring > 0, "no highlight drawn around the member in the other view"
    page.screenshot(path=str(artefact(tmp_path, "explore-learned.png")), full_page=True)

    # The slider, moved with the keyboard, shows each snapshot's members.
    page.focus("#generation")
    page.keyboard.press("Home")
    for generation in (0, 3, 6):
        size = len(rows(learned / "archives" / f"g{generation}.csv"))
        assert page.get_attribute("#generation-label", "data-generation") == str(generation)
        assert int(page.get_attribute("#gt-scatter", "data-count")) == size
        assert int(page.get_attribute("#latent-scatter", "data-count")) == size
        assert page.get_attribute("#curves", "data-generation") == str(generation)
        page.keyboard.press("ArrowRight")
    assert page.get_attribute("#generation-label", "data-generation") == "11"
    page.close()


def test_a_box_selects_the_same_members_in_both_views(browser, learned):
    page = Page(browser, learned / "explore.html")
    gt = page.pixels("gt")
    xs, ys = sorted(p[0] for p in gt), sorted(p[1] for p in gt)

    def clear(values, v, step):
        """v moved by whole pixels until no point lies within 1.5 pixels of it (a mouse
        event's coordinates may be rounded)."""
        v = round(v)
        while any(abs(u - v) < 1.5 for u in values):
            v += step
        return v

    box = (clear(xs, xs[len(xs) // 4], -1), clear(ys, ys[len(ys) // 4], -1),
           clear(xs, xs[3 * len(xs) // 4], 1), clear(ys, ys[3 * len(ys) // 4], 1))
    inside = sum(box[0] <= x <= box[2] and box[1] <= y <= box[3] for x, y in gt)
    page.mouse.move(box[0], box[1])
    page.mouse.down()
    page.mouse.move((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
    page.mouse.move(box[2], box[3])
    page.mouse.up()
    assert 0 < inside < len(gt)
    assert int(page.get_attribute("#selection-info", "data-count")) == inside
    # The latent view greys the others: a selected member keeps its colour there.
    assert page.evaluate("explorer.state.selected.reduce((a, b) => a + b, 0)") == inside
    page.close()


def test_a_run_of_a_task_of_ones_own_from_python(browser, tmp_path):
    try:
        import aurora_qd
        import numpy as np
    except ImportError as e:
        pytest.fail(f"aurora_qd is not installed ({e}): pip install ./python, as .ci/run does")

    s = aurora_qd.Search(genotype_len=4, gene_bounds=(-1, 1), sensory_shape=(10, 2),
                         variant="incremental", encoder="mlp", generations=4, threads=1,
                         out=tmp_path / "own")
    while s.generation < 4:
        g = s.ask()
        path = np.cumsum(np.repeat(g.reshape(len(g), 2, 2), 5, axis=1) / 10.0, axis=1)
        s.tell(path, ground_truth=path[:, -1])
    run = s.finish()
    page = Page(browser, run.explore())
    assert int(page.get_attribute("#gt-scatter", "data-count")) == len(run.archive)
    member = isolated(page)
    x, y = page.evaluate(f"explorer.pixelOf('gt', {member})")
    page.mouse.click(x, y)
    page.wait_for_selector(f"#trajectory-panel[data-id='{member}']")
    assert "the sensory data the run saved" in page.inner_text("#trajectory-panel")
    saved = np.loadtxt(run.path / "sensory.csv", delimiter=",", skiprows=1)[member]
    shown = np.array(page.evaluate(f"explorer.trajectory({member})"))
    span = np.ptp(np.loadtxt(run.path / "sensory.csv", delimiter=",", skiprows=1))
    assert np.abs(shown - saved).max() <= span / 65535 + 1e-9
    page.close()


@pytest.mark.parametrize("name,args,says", [
    ("handcoded", ["--generations", 3], "No encoder: the handcoded variant"),
    ("air-hockey", ["--task", "air-hockey", "--variant", "incremental", "--generations", 4,
                    "--offspring", 20, "--epochs", 3, "--set", "retrain_after=[2]"], "model-2.json"),
    ("maze", ["--task", "maze", "--variant", "incremental", "--generations", 3, "--offspring",
              10, "--epochs", 2, "--set", "retrain_after=[1]"], "Sensory image (left)"),
])
def test_each_task_and_variant_opens_and_tells_a_story(browser, tmp_path, name, args, says):
    dir = tmp_path / name
    aurora("run", *args, "--out", dir, "--quiet", "--no-figures")
    aurora("explore", dir)
    page = Page(browser, dir / "explore.html")
    assert int(page.get_attribute("#gt-scatter", "data-count")) == len(rows(dir / "archive.csv"))
    page.evaluate("explorer.showMember(0)")
    page.wait_for_selector("#trajectory-panel[data-id='0']")
    assert says in page.inner_text("#trajectory-panel")
    page.screenshot(path=str(artefact(tmp_path, f"explore-{name}.png")), full_page=True)
    page.close()


def test_a_run_in_progress_says_so(browser, learned, tmp_path):
    dir = tmp_path / "going"
    shutil.copytree(learned, dir)
    (dir / "archive.csv").unlink()
    aurora("explore", dir, "--force")
    page = Page(browser, dir / "explore.html")
    assert "Run in progress: the latest snapshot is generation 6" in page.inner_text("#status")
    size = len(rows(dir / "archives" / "g6.csv"))
    assert int(page.get_attribute("#gt-scatter", "data-count")) == size
    page.close()
