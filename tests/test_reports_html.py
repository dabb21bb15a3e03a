"""``--html`` reports (issue 12): self-contained, figures that decode, numbers equal to the JSON report.

One run of each command (``identify`` on simulated kr270 data, ``doe design`` on planar2r with the
trade-off, ``doe evaluate`` of a kr270 plan with Monte-Carlo trials) writes its JSON report and its
HTML report; the tests read the page with ``html.parser`` and check it against the JSON of the same
run, then render it with a real headless browser (Debian's chromium) when one is installed.
"""

import base64
import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from doe.plan import Plan, plan_to_csv
from identify import measurements_to_csv
from identify.__main__ import main as identify_main
from test_identify_support import simulate_measurements

KR_PLAN = Plan(np.array([[38, -144, 110, 79, -35, -9], [-70, -3, 4, -160, 64, -69],
                         [-36, -11, -95, -8, 95, 16], [-53, -57, 106, -93, 123, 110],
                         [-167, -81, 19, -66, 122, 58], [137, -127, 33, -8, 57, -37]], float),
               np.array([3, 3, 3, 3, 3, 3]))


class Page(HTMLParser):
    """What the tests look at in a report: images, links, keyed numbers, tags, verdict."""

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.images, self.urls, self.tags, self.numbers = [], [], set(), {}
        self._key, self._text, self._in_verdict, self.verdict = None, "", False, ""
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.add(tag)
        if tag == "img":
            self.images.append(a.get("src", ""))
        for name in ("src", "href", "action", "data", "poster"):
            if name in a:
                self.urls.append(a[name])
        if "data-key" in a:
            self._key, self._text = a["data-key"], ""
        if a.get("id") == "verdict":
            self._in_verdict = True

    def handle_endtag(self, tag):
        if self._key is not None:
            self.numbers[self._key] = self._text.strip()
            self._key = None
        self._in_verdict = False

    def handle_data(self, data):
        if self._key is not None:
            self._text += data
        if self._in_verdict:
            self.verdict += data


def _lookup(document, key):
    value = document
    for part in key.split("."):
        value = value[int(part)] if isinstance(value, list) else value[part]
    return value


_NUMBER = re.compile(r"([+-]?)(\d+)(?:\.(\d*))?(?:e([+-]?\d+))?")


def number_mismatches(page, document):
    """Keyed numbers of ``page`` that differ from ``document`` by more than their last shown digit.

    A number shown with d decimals (and exponent e) stands for the JSON value when they differ by at
    most half a unit in the last place, 0.5 * 10^(e - d), plus 1e-12 relative for binary rounding.
    """
    bad = []
    for key, text in page.numbers.items():
        value = _lookup(document, key)
        m = _NUMBER.fullmatch(text)
        if m is None or value is None:
            bad.append((key, text, value))
            continue
        decimals = len(m.group(3) or "")
        exponent = int(m.group(4) or 0)
        shown = float(text)
        if abs(shown - float(value)) > 0.5 * 10.0 ** (exponent - decimals) + 1e-12 * abs(float(value)):
            bad.append((key, text, value))
    return bad


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """Run the three commands once; (html text, json document, extra) per report kind."""
    d = tmp_path_factory.mktemp("reports")
    out = {}
    robot = model.load_robot("kr270")
    data = simulate_measurements(robot, np.random.default_rng(12), n_configs=12, n_stations=1, missing=0.0)
    xyz = data[0].xyz.copy()
    xyz[OUTLIER_ROW, 0] += 2.0                 # a gross error (40 sigma) on point 2 of config c5
    meas = d / "meas.csv"
    meas.write_text(measurements_to_csv(dataclasses.replace(data[0], xyz=xyz)))
    assert identify_main([str(meas), "-o", str(d / "result.json"), "--html", str(d / "identify.html")]) == 0
    out["identify"] = (d / "identify.html", json.loads((d / "result.json").read_text()), meas)

    assert doe_main(["design", "--robot", "planar2r", "--measurements", "6", "--candidates", "200",
                     "--tradeoff", "-o", str(d / "plan.csv"), "--report", str(d / "design.json"),
                     "--html", str(d / "design.html")]) == 0
    out["design"] = (d / "design.html", json.loads((d / "design.json").read_text()), None)

    plan = d / "kr_plan.csv"
    plan.write_text(plan_to_csv(KR_PLAN))
    assert doe_main(["evaluate", str(plan), "--trials", "12", "--report", str(d / "evaluate.json"),
                     "--html", str(d / "evaluate.html")]) == 0
    out["evaluate"] = (d / "evaluate.html", json.loads((d / "evaluate.json").read_text()), plan)
    return out


OUTLIER_ROW, OUTLIER_CONFIG = 4 * 3 + 1, "c5"
KINDS = ["identify", "design", "evaluate"]

# Numbers each report must show (beside the per-parameter ones checked below): a report that
# dropped its table would otherwise pass the equality test with nothing to compare.
REQUIRED = {
    "identify": ["sigma", "chi2_dof", "dof", "iterations", "residuals.before.distance.rms",
                 "residuals.after.distance.rms", "residuals.after.coordinate.max", "tool_points.0.estimate.0",
                 "stations.0.translation.2"],
    "design": ["rho0", "bound", "efficiency", "measurements", "poses", "sigma", "candidates", "random_rho0",
               "d_optimal_rho0", "tradeoff.0.rho0", "feasibility.joint_margin", "feasibility.link_radius_mm"],
    "evaluate": ["rho0", "mc_rho0", "mc_ci95.0", "mc_ci95.1", "trials", "uncompensated_rms",
                 "mc_rho0_per_test_pose.0"],
}
FIGURES = {"identify": 4, "design": 2, "evaluate": 2}


@pytest.mark.parametrize("kind", KINDS)
def test_report_numbers_equal_the_json_report_of_the_same_run(reports, kind):
    path, document, _ = reports[kind]
    page = Page(path.read_text())
    keys = set(REQUIRED[kind])
    if kind == "identify":
        keys |= {f"parameters.{i}.deviation" for i in range(len(document["parameters"]))}
        keys |= {f"parameters.{i}.ci95.1" for i in range(len(document["parameters"]))}
    assert keys <= set(page.numbers), sorted(keys - set(page.numbers))
    assert number_mismatches(page, document) == []
    # The comparison can fail: a page of a slightly different run is caught.
    altered = json.loads(json.dumps(document))
    target = REQUIRED[kind][0]
    parent, last = (target.rsplit(".", 1) + [None])[:2] if "." in target else (None, target)
    holder = altered if parent is None else _lookup(altered, parent)
    holder[last] = holder[last] * 1.001 + 1e-6
    assert [k for k, _, _ in number_mismatches(page, altered)] == [target]


@pytest.mark.parametrize("kind", KINDS)
def test_report_is_self_contained_and_every_figure_decodes(reports, kind):
    path, _, _ = reports[kind]
    text = path.read_text()
    page = Page(text)
    assert not {"script", "link", "iframe", "object", "embed"} & page.tags
    assert "@import" not in text and not re.search(r"url\(\s*['\"]?(https?:)?//", text)
    assert not [u for u in page.urls if re.match(r"\s*(https?:)?//", u, re.I)]
    assert len(page.images) >= FIGURES[kind]
    for src in page.images:
        head, _, data = src.partition(",")
        assert head in ("data:image/svg+xml;base64", "data:image/png;base64"), head[:40]
        raw = base64.b64decode(data, validate=True)
        if head.startswith("data:image/png"):
            assert raw[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            root = ET.fromstring(raw)
            assert root.tag == "{http://www.w3.org/2000/svg}svg"
            for element in root.iter():        # an SVG may embed rasters, never fetch them
                for name, value in element.attrib.items():
                    if name.endswith("href"):
                        assert value.startswith(("data:", "#")), value[:60]
            assert len(list(root.iter())) > 50            # a drawing, not an empty canvas
    assert page.verdict.strip()


def _figures(text):
    """Decoded SVG figures of a page, in order."""
    return [base64.b64decode(src.partition(",")[2]).decode() for src in Page(text).images
            if src.startswith("data:image/svg+xml")]


def test_outliers_of_result_json_are_listed_and_marked(reports):
    path, document, _ = reports["identify"]
    if "outliers" not in document:
        pytest.skip("result.json has no 'outliers' (issue 13's detection is not on this branch)")
    flagged = {o["config"] for o in document["outliers"]}
    assert OUTLIER_CONFIG in flagged                   # the 2 mm error we put in is found
    text = path.read_text()
    assert re.search(r'<tr class="flag"><td>' + OUTLIER_CONFIG + "</td>", text)
    bars = _figures(text)[0]                           # residuals per configuration
    assert "#d62728" in bars                           # red bar(s): matplotlib's tab:red


def test_plan_figure_draws_trackers_keep_out_boxes_and_station_columns():
    # A plan with tracker placements and a robot with a keep-out box (issue 14), as doe.plan.Plan
    # and model.Robot carry them: stations per pose, trackers by station id, visible points.
    from doe.design_html import plan_section

    robot = model.load_robot("kr270").replace(
        keep_out=((np.array([500.0, -500.0, 0.0]), np.array([900.0, 500.0, 400.0])),))
    plan = Plan(KR_PLAN.q[:4], np.ones(4, int), stations=("S1", "S1", "S2", "S2"),
                trackers={"S1": np.array([3000.0, 0.0, 500.0]), "S2": np.array([0.0, 3000.0, 500.0])},
                points=np.array([[1, 1, 0], [1, 1, 1], [0, 1, 1], [1, 0, 1]], bool))
    html = plan_section(robot, plan, robot.test_pose[None, :])
    assert "<th>station</th>" in html and "<td>1;2</td>" in html and "<td>2;3</td>" in html
    assert "keep-out" in html and "tracker placements" in html
    svg = _figures(html)[0]
    ET.fromstring(svg)
    assert "Poly3DCollection" in svg                    # the keep-out box
    assert "<!--   S1 -->" in svg and "<!--   S2 -->" in svg    # placements labelled by station id


def test_provenance_names_the_command_the_inputs_and_their_sha256(reports):
    import hashlib

    path, _, meas = reports["identify"]
    text = path.read_text()
    assert hashlib.sha256(meas.read_bytes()).hexdigest() in text
    robot_file = Path(model.__file__).parent / "robots" / "kr270.toml"
    assert hashlib.sha256(robot_file.read_bytes()).hexdigest() in text
    assert f"python -m identify {meas} -o" in text
    for package in ("numpy", "cvxpy", "clarabel", "qpsolvers", "Python"):
        assert f"<dt>{package}</dt>" in text
    _, _, plan = reports["evaluate"]
    assert hashlib.sha256(plan.read_bytes()).hexdigest() in reports["evaluate"][0].read_text()


def test_html_next_to_a_missing_directory_is_exit_2_and_writes_nothing(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,-90,1\n2,0,90,1\n")
    status = doe_main(["evaluate", str(plan), "--robot", "planar2r", "--report", str(tmp_path / "e.json"),
                       "--html", str(tmp_path / "missing" / "e.html")])
    err = capsys.readouterr().err
    assert status == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "e.json").exists()


def test_command_line_start_does_not_import_matplotlib():
    code = ("import sys, doe.__main__, identify.__main__, model.__main__; "
            "print(sorted(m for m in ('matplotlib', 'cvxpy', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout
    assert "matplotlib" not in out


# --- a real browser -------------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# Injected into a COPY of each report (the reports themselves carry no script): counts images that
# did not decode and script errors, and writes them where --dump-dom shows them.
PROBE = """<script>
window.__errors = 0; window.addEventListener('error', function () { window.__errors += 1; });
window.addEventListener('load', function () {
  var broken = 0, images = document.images;
  for (var i = 0; i < images.length; i++) {
    if (!(images[i].complete && images[i].naturalWidth > 0)) { broken += 1; }
  }
  document.body.setAttribute('data-probe', 'images=' + images.length + ' broken=' + broken +
                             ' errors=' + window.__errors + ' width=' + document.body.scrollWidth);
});
</script>"""


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it with apt-get "
                                              "when it can; 'apt-get install -y chromium')")
def test_reports_render_in_headless_chromium(reports, tmp_path):
    from matplotlib import image

    runs = {}
    for kind in KINDS:
        path = reports[kind][0]
        probe = tmp_path / f"{kind}.html"
        probe.write_text(path.read_text().replace("</body>", PROBE + "</body>"))
        shot = tmp_path / f"{kind}.png"
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--host-resolver-rules=MAP * ~NOTFOUND", "--disable-dev-shm-usage",
               f"--user-data-dir={tmp_path / ('profile-' + kind)}",
               "--enable-logging=stderr", "--v=0", "--hide-scrollbars", "--window-size=1366,1000",
               f"--screenshot={shot}", "--dump-dom", probe.as_uri()]
        runs[kind] = (subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), shot)
    for kind, (proc, shot) in runs.items():
        dom, log = proc.communicate(timeout=120)
        assert proc.returncode == 0, log[-2000:]
        m = re.search(r'data-probe="images=(\d+) broken=(\d+) errors=(\d+) width=(\d+)"', dom)
        assert m, f"{kind}: the page did not finish loading\n{log[-2000:]}"
        images, broken, errors, width = map(int, m.groups())
        assert images >= FIGURES[kind] and broken == 0 and errors == 0, m.group(0)
        assert width <= 1366                                       # no horizontal scrolling on a laptop
        console = [line for line in log.splitlines() if ":CONSOLE" in line]
        assert console == [], console                               # no failed load, no warning
        pixels = image.imread(shot)[..., :3]
        ink = np.mean(np.any(pixels < 0.85, axis=-1))
        assert pixels.shape[:2] == (1000, 1366) and ink > 0.02, (kind, ink)   # not a blank page


def test_monte_carlo_progress_shows_on_a_terminal_only(tmp_path):
    # stderr on a pseudo-terminal: the progress line is drawn (the pipe case, nothing on stderr, is
    # test_loop_evaluate.test_cli_report_with_trials).
    import os
    import pty

    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,-10,1\n2,0,10,1\n")
    leader, follower = pty.openpty()
    proc = subprocess.run([sys.executable, "-m", "doe", "evaluate", str(plan), "--robot", "planar2r",
                           "--sigma", "1", "--trials", "8"], stdout=subprocess.PIPE, stderr=follower,
                          cwd=Path(__file__).resolve().parents[1], timeout=120)
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    os.close(leader)
    assert proc.returncode == 0
    assert b"Monte Carlo [" in seen and b"8/8 trials" in seen
    assert b"Monte Carlo [" not in proc.stdout
