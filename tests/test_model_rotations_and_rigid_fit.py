"""Rotation vectors near pi, and the rigid fit of collinear tools (review findings)."""

import numpy as np
import pytest

from model.rotations import rotation_from_vector, vector_from_rotation
from model.tool import moved_tcp, rigid_fit, tcp_sensitivity


@pytest.mark.parametrize("theta", [1e-7, 1e-3, 1.0, np.pi - 2e-4, np.pi - 9.9e-5, np.pi - 1e-6, np.pi])
def test_rotation_vector_round_trip_to_machine_precision(theta):
    # arccos and the (R + I)/2 row lost ~1e-4 rad within 1e-4 rad of pi (0.7 mm at 5 m).
    rng = np.random.default_rng(3)
    for _ in range(100):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        R = rotation_from_vector(k * theta)
        assert np.abs(rotation_from_vector(vector_from_rotation(R)) - R).max() < 1e-10


def test_two_point_tool_unchanged_points_give_the_identity():
    u = np.array([[277.23, -46.53, -93.87], [276.49, -48.25, 94.05]])
    R, t = rigid_fit(u, u)
    assert np.allclose(R, np.eye(3), atol=1e-12) and np.allclose(t, 0.0, atol=1e-9)
    assert np.allclose(moved_tcp(u, [277.0, 50.0, 0.0], u), [277.0, 50.0, 0.0], atol=1e-9)


def test_collinear_tool_moves_the_tcp_by_the_smallest_rotation():
    # Exact for the points; to first order the same TCP motion as tcp_sensitivity's pseudo-inverse.
    rng = np.random.default_rng(4)
    u = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [250.0, 0.0, 0.0]])
    tcp = np.array([50.0, 80.0, -20.0])
    d = 1e-4 * rng.normal(size=u.shape)
    # A rigid displacement of the line (points stay collinear): small rotation + translation.
    R_true = rotation_from_vector([0.0, 1e-4, -2e-4])
    y = u @ R_true.T + np.array([1e-3, -2e-3, 5e-4])
    R, t = rigid_fit(u, y)
    assert np.abs(u @ R.T + t - y).max() < 1e-10
    S = tcp_sensitivity(u, tcp)
    predicted = tcp + np.einsum("ajb,jb->a", S, y - u)
    assert np.allclose(moved_tcp(u, tcp, y), predicted, atol=1e-8)
    # A generic (non-rigid) small perturbation also agrees to first order.
    y2 = u + d
    predicted2 = tcp + np.einsum("ajb,jb->a", S, d)
    assert np.allclose(moved_tcp(u, tcp, y2), predicted2, atol=1e-6)


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    # mkstemp's temporary file is 0600; an output file must not stay unreadable to others.
    import os

    from model.cli_support import write_text_atomic

    umask = os.umask(0o022)
    try:
        path = tmp_path / "out.txt"
        write_text_atomic(path, "x\n")
        assert path.stat().st_mode & 0o777 == 0o644
        path.chmod(0o600)
        write_text_atomic(path, "y\n")               # replacing keeps the file's own mode
        assert path.stat().st_mode & 0o777 == 0o600 and path.read_text() == "y\n"
    finally:
        os.umask(umask)


def test_closed_pipe_is_no_traceback():
    # Far more output than a pipe buffer, read by `head -1`: the writer meets a closed pipe.
    import subprocess
    import sys

    script = ("import sys; from model.cli_support import run_command; "
              "sys.exit(run_command(lambda a: [print(i) for i in range(10**6)] and None, None, 'p'))")
    p = subprocess.run(f"{sys.executable} -c \"{script}\" | head -1", shell=True, capture_output=True,
                       text=True)
    assert p.stdout == "0\n"
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
