"""`spinal view` serves the rerun web viewer on 127.0.0.1 only, and the viewer draws every view of a run's and a
study's recording in headless chromium (issue 17, items 4 and 6)."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from spinal.cli import main as spinal
from tests.view.viewer_helpers import ViewProcess, drawn, error_pixels, region, wait_until_drawn

# view regions of the run blueprint (spinal.blueprints.run_blueprint): columns 4:3:3; films 2 x 2; texts over
# LP charts 3:2 (fractions of the viewer's area)
RUN_VIEWS = {"spine": (0.0, 0.0, 0.4, 1.0), "film small.0/1": (0.4, 0.0, 0.55, 0.5),
             "film small.0/2": (0.55, 0.0, 0.7, 0.5), "film small.1/1": (0.4, 0.5, 0.55, 1.0),
             "film small.1/2": (0.55, 0.5, 0.7, 1.0), "summary": (0.7, 0.0, 1.0, 0.6), "LP": (0.7, 0.6, 1.0, 1.0)}
# study blueprint: charts against sigma (grid) over slack distributions 3:2 | trials' postures | texts
STUDY_VIEWS = {"against sigma": (0.0, 0.0, 0.4, 0.6), "slack distribution": (0.0, 0.6, 0.4, 1.0),
               "postures": (0.4, 0.0, 0.7, 1.0), "report": (0.7, 0.0, 1.0, 1.0)}


def bone_pixels(pixels: np.ndarray) -> int:
    """Pixels of the vertebrae's bone colour (lit or shaded: warm, light)."""
    r, g, b = (pixels[..., k].astype(int) for k in range(3))
    return int(np.sum((r > 120) & (r - b > 15) & (r - b < 90) & (g > b) & (r >= g)))


@pytest.fixture
def served(request):
    started = []

    def serve(recording, port=0, extra=()):
        view = ViewProcess(recording, port, extra)
        started.append(view)
        return view

    yield serve
    for view in started:
        view.stop()


def test_view_listens_on_loopback_only(run_recording, served, bound_addresses):
    view = served(run_recording)
    assert view.url.startswith("http://127.0.0.1:")
    ports = view.ports()
    assert len(ports) == 2, view.url                      # the page and the recording's proxy
    for port in ports:
        assert bound_addresses(port) == {"0100007F"}, f"port {port} listens on {bound_addresses(port)} (hex)"


def test_view_takes_both_ports_for_an_ssh_tunnel(run_recording, served, bound_addresses):
    from spinal.ports import free_port
    page, proxy = free_port(), free_port()
    view = served(run_recording, page, ("--proxy-port", str(proxy)))
    assert view.ports() == [page, proxy]
    assert bound_addresses(page) == bound_addresses(proxy) == {"0100007F"}


def test_view_rejects_a_port_in_use_and_out_of_range(run_recording, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert spinal(["view", str(run_recording), "--port", str(port)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"port {port}" in err[0] and "in use" in err[0]
    assert spinal(["view", str(run_recording), "--port", "80"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--port" in err and "1024-65535" in err


@pytest.mark.parametrize("command", ["view", "review"])
def test_view_and_review_reject_a_file_that_is_not_a_recording(tmp_path, capsys, command):
    bad = tmp_path / "notes.rrd"
    bad.write_text("not a recording")
    assert spinal([command, str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.rrd" in err[0] and "not a rerun recording" in err[0]


def test_view_and_review_reject_a_truncated_recording_in_one_line(run_recording, tmp_path, capsys):
    """A recording cut short (a copy that was killed): refused, by view before anything is served
    (its check, called directly: were it not refused the command would serve it and not return)."""
    from spinal.errors import InputError
    from spinal.view import check_recording

    bad = tmp_path / "damaged.rrd"
    bad.write_bytes(run_recording.read_bytes()[: run_recording.stat().st_size // 2])
    with pytest.raises(InputError, match="damaged.rrd.*not a rerun recording"):
        check_recording(bad)
    assert spinal(["review", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged.rrd" in err[0] and "not a rerun recording" in err[0], err   # no warning line


def check_views(image: np.ndarray, views: dict) -> None:
    blank = [name for name, box in views.items() if not drawn(region(image, box))]
    assert not blank, f"views not drawn: {blank}"


def test_web_viewer_draws_the_run_recording(run_recording, served, gl_browser):
    view = served(run_recording)
    gl_browser.get(view.url)
    image = wait_until_drawn(gl_browser, RUN_VIEWS, lambda im: bone_pixels(region(im, RUN_VIEWS["spine"])) > 2000)
    check_views(image, RUN_VIEWS)
    assert bone_pixels(region(image, RUN_VIEWS["spine"])) > 2000, "no vertebrae drawn in the 3-D view"
    assert error_pixels(region(image, RUN_VIEWS["summary"], margin=0.0)) == 0, "the summary view shows an error"


def test_web_viewer_draws_the_study_recording(study_recording, served, gl_browser):
    view = served(study_recording)
    gl_browser.get(view.url)
    image = wait_until_drawn(gl_browser, STUDY_VIEWS, lambda im: bone_pixels(region(im, STUDY_VIEWS["postures"])) > 500)
    check_views(image, STUDY_VIEWS)
    assert error_pixels(region(image, STUDY_VIEWS["report"], margin=0.0)) == 0, "the report view shows an error"


def test_native_viewer_needs_a_display(run_recording, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert spinal(["view", str(run_recording), "--native"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--native" in err[0] and "no display" in err[0]
