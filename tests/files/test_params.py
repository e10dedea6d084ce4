"""Parameter presets and validation (DESIGN.md section 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REPO

from wiggle.errors import InputError
from wiggle.files.parameters import load_params
from wiggle.params import MethodParams, Params

DEFAULT = REPO / "profiles" / "default.toml"
STUDY = REPO / "profiles" / "study-icar2021.toml"


def test_builtin_defaults_are_the_papers_values():
    p = Params()
    m, h, d = p.method, p.haptic, p.device
    assert (m.rate_hz, m.window_s) == (100.0, 1.0)
    assert m.window_samples() == 100
    assert (m.sigma_min_m, m.sigma_max_m) == (0.0707, 0.3)
    assert (m.k_min_n_per_m, m.k_max_n_per_m) == (100.0, 1000.0)
    assert (h.max_deviation_m, h.force_min_n, h.force_max_n, h.force_limit_n) == (
        0.05,
        0.2,
        0.8,
        0.88,
    )
    assert d.frame == "identity"
    assert d.scale == pytest.approx(math.sqrt(2) * 0.3 / 0.05)
    np.testing.assert_array_equal(d.rotation, np.eye(3))


def test_default_toml_equals_builtin_defaults():
    loaded = load_params(DEFAULT)
    builtin = Params()
    a, b = loaded.to_dict(), builtin.to_dict()
    assert a.pop("origin") == str(DEFAULT)
    b.pop("origin")
    assert a == b
    assert load_params(None) == builtin


def test_study_preset():
    p = load_params(STUDY)
    assert p.method.sigma_min_m == 0.08
    assert p.method.sigma_max_m == 0.5
    assert p.method.k_min_n_per_m == 100.0 and p.method.k_max_n_per_m == 1000.0
    assert p.method.window_samples() == 100
    # "auto" scale follows sigma_max: sqrt(2) * 0.5 / 0.05
    assert p.device.scale == pytest.approx(math.sqrt(2) * 0.5 / 0.05)


def test_window_samples_at_another_rate():
    m = MethodParams(window_s=0.5)
    assert m.window_samples() == 50
    assert m.window_samples(1000.0) == 500


def test_round_trip_through_dict():
    p = load_params(STUDY)
    q = Params.from_dict(p.to_dict(), origin="again")
    assert q.method == p.method and q.haptic == p.haptic and q.device == p.device


def test_quaternion_frame_and_touch(tmp_path):
    f = tmp_path / "q.toml"
    s = math.sqrt(0.5)
    f.write_text(f"[device]\nframe = [0.0, 0.0, {s!r}, {s!r}]\nscale = 2.5\n")
    p = load_params(f)
    assert p.device.scale == 2.5
    np.testing.assert_allclose(p.device.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # JSON round trip keeps a quaternion frame
    assert Params.from_dict(p.to_dict()).device.frame == pytest.approx(p.device.frame)
    f.write_text('[device]\nframe = "touch"\n')
    r = load_params(f).device.rotation
    np.testing.assert_array_equal(r @ [1, 0, 0], [0, -1, 0])  # x_d -> -y
    np.testing.assert_array_equal(r @ [0, 1, 0], [0, 0, 1])  # y_d -> z
    np.testing.assert_array_equal(r @ [0, 0, 1], [-1, 0, 0])  # z_d -> -x
    # "auto" (the presets'): identity until a source with a frame of its own resolves it;
    # a frame named is explicit, and the shipped presets name none
    f.write_text('[device]\nframe = "auto"\n')
    auto = load_params(f)
    assert auto.device.frame == "identity" and not auto.frame_explicit
    f.write_text('[device]\nframe = "identity"\n')
    assert load_params(f).frame_explicit
    for preset in ("default", "study-icar2021"):
        assert not load_params(preset).frame_explicit, preset


def test_partial_file_keeps_other_defaults(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[method]\nwindow_s = 0.5\n")
    p = load_params(f)
    assert p.method.window_s == 0.5 and p.method.window_samples() == 50
    assert p.method.sigma_max_m == 0.3 and p.haptic == Params().haptic


BAD = [
    ("unknown-key", "[method]\nwindow_sec = 1.0\n", "method.window_sec"),
    ("unknown-key-device", "[device]\nrotation = 1\n", "device.rotation"),
    ("unknown-table", "[methods]\nrate_hz = 100.0\n", "methods"),
    ("not-a-table", "method = 3\n", "method"),
    ("non-number", '[method]\nrate_hz = "fast"\n', "method.rate_hz"),
    ("bool", "[haptic]\nforce_min_n = true\n", "haptic.force_min_n"),
    ("negative", "[haptic]\nforce_limit_n = -0.88\n", "haptic.force_limit_n"),
    ("zero", "[method]\nk_min_n_per_m = 0\n", "method.k_min_n_per_m"),
    ("nan", "[method]\nsigma_max_m = nan\n", "method.sigma_max_m"),
    ("inf", "[method]\nrate_hz = inf\n", "method.rate_hz"),
    ("sigma-equal", "[method]\nsigma_min_m = 0.3\n", "method.sigma_min_m"),
    ("sigma-reversed", "[method]\nsigma_min_m = 0.4\nsigma_max_m = 0.2\n", "method.sigma_min_m"),
    (
        "k-reversed",
        "[method]\nk_min_n_per_m = 1000.0\nk_max_n_per_m = 100.0\n",
        "method.k_min_n_per_m",
    ),
    ("force-reversed", "[haptic]\nforce_min_n = 0.8\nforce_max_n = 0.2\n", "haptic.force_min_n"),
    ("window-2-samples", "[method]\nwindow_s = 0.02\n", "method.window_s"),
    ("window-low-rate", "[method]\nrate_hz = 2.0\n", "method.window_s"),
    ("bad-frame", '[device]\nframe = "openhaptics"\n', "device.frame"),
    ("frame-number", "[device]\nframe = 1\n", "device.frame"),
    ("quat-3", "[device]\nframe = [0.0, 0.0, 1.0]\n", "device.frame"),
    ("quat-non-unit", "[device]\nframe = [0.0, 0.0, 0.0, 2.0]\n", "device.frame"),
    ("quat-zero", "[device]\nframe = [0.0, 0.0, 0.0, 0.0]\n", "device.frame"),
    ("quat-strings", '[device]\nframe = ["a", 0.0, 0.0, 1.0]\n', "device.frame"),
    ("scale-negative", "[device]\nscale = -2.0\n", "device.scale"),
    ("scale-word", '[device]\nscale = "big"\n', "device.scale"),
]


@pytest.mark.parametrize("name,text,key", BAD, ids=[b[0] for b in BAD])
def test_bad_value_names_the_key(tmp_path, name, text, key):
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    with pytest.raises(InputError) as exc:
        load_params(f)
    msg = str(exc.value)
    assert key in msg
    assert str(f) in msg
    assert "\n" not in msg


def test_bad_toml_syntax(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[method\nrate_hz = 100.0\n")
    with pytest.raises(InputError) as exc:
        load_params(f)
    assert str(f) in str(exc.value) and "TOML" in str(exc.value)
    assert "line 1" in str(exc.value)


@pytest.mark.parametrize("kind", ["missing", "directory", "binary"])
def test_unreadable_parameter_file(tmp_path, kind):
    f = tmp_path / "p.toml"
    if kind == "directory":
        f.mkdir()
    elif kind == "binary":
        f.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(InputError) as exc:
        load_params(f)
    assert str(f) in str(exc.value)


def test_with_method_validates():
    p = Params()
    assert p.with_method(window_s=0.5).method.window_s == 0.5
    with pytest.raises(InputError, match=r"method\.sigma_min_m"):
        p.with_method(sigma_min_m=0.9)
