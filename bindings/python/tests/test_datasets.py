"""mpg.datasets: generation, a save/load roundtrip, and clear errors for broken files."""

import os

import numpy as np
import pytest

import mpg
from mpg import datasets

GRID = "MPG-GridCorners-BottomLeft-v0"


def test_generate_gives_numpy_dicts():
    d = datasets.generate(GRID, episodes=4, seed=3)
    t = d["rewards"].shape[0]
    assert d["observations"].shape == (t, 3) and d["observations"].dtype == np.float32
    assert d["actions"].shape == (t, 1)
    assert d["terminals"].dtype == np.bool_ and d["episode_seeds"].dtype == np.uint64
    assert d["episode_lengths"].sum() == t and len(d["episode_starts"]) == 4
    assert d["tasks"] == [GRID]
    assert d["metadata"]["policy"] == "expert:grid-shortest-path"
    eps = datasets.episodes(d)
    assert len(eps) == 4 and all(e["successes"].any() for e in eps)
    again = datasets.generate(GRID, episodes=4, seed=3)
    for k in ("observations", "actions", "episode_seeds"):
        np.testing.assert_array_equal(d[k], again[k])


def test_roundtrip(tmp_path):
    stem = tmp_path / "grid-demos"
    d = datasets.generate(GRID, episodes=3, seed=1, path=stem)
    assert (tmp_path / "grid-demos.npz").exists() and (tmp_path / "grid-demos.json").exists()
    loaded = datasets.load(stem)
    for k, v in d.items():
        if k == "metadata":
            continue
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(loaded[k], v)
            assert loaded[k].dtype == v.dtype
        else:
            assert loaded[k] == v
    assert loaded["metadata"]["num_episodes"] == 3
    # The .npz is an ordinary numpy file too.
    with np.load(tmp_path / "grid-demos.npz") as z:
        np.testing.assert_array_equal(z["observations"], d["observations"])
    # Saving a loaded dict writes the same bytes.
    datasets.save(loaded, tmp_path / "copy")
    assert (tmp_path / "copy.npz").read_bytes() == (tmp_path / "grid-demos.npz").read_bytes()


def test_truncated_file_names_the_file(tmp_path):
    stem = tmp_path / "demos"
    datasets.generate(GRID, episodes=2, seed=0, path=stem)
    npz = tmp_path / "demos.npz"
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])
    with pytest.raises(mpg.DatasetFormatError, match="demos.npz") as e:
        datasets.load(stem)
    assert e.value.path is not None and e.value.path.endswith("demos.npz")
    assert "truncated" in str(e.value)


def test_missing_file_is_an_io_error(tmp_path):
    with pytest.raises(mpg.MpgIOError) as e:
        datasets.load(tmp_path / "nothing")
    assert isinstance(e.value, OSError) and "nothing" in str(e.value)


def test_bad_generate_arguments():
    with pytest.raises(mpg.InvalidValueError):
        datasets.generate(GRID, episodes=0)
    with pytest.raises(mpg.UnknownEnvError):
        datasets.generate("MPG-Nope-v0")
    with pytest.raises(mpg.InvalidOptionsError, match="bogus"):
        datasets.generate(GRID, episodes=1, bogus=True)


def test_inconsistent_dict_is_rejected(tmp_path):
    d = datasets.generate(GRID, episodes=2, seed=0)
    d["rewards"] = d["rewards"][:-1]
    with pytest.raises(mpg.MpgError):
        datasets.save(d, tmp_path / "bad")
    del d["rewards"]
    with pytest.raises(mpg.InvalidValueError, match="rewards"):
        datasets.save(d, tmp_path / "bad")


def test_preset():
    p = datasets.preset("grid")
    assert p["targets"][0][0] == GRID
    with pytest.raises(mpg.InvalidOptionsError):
        datasets.preset("nope")


def test_minari_export_without_minari_is_clear():
    import importlib.util

    d = datasets.generate(GRID, episodes=1, seed=0)
    if importlib.util.find_spec("minari") is not None:
        pytest.skip("minari is installed")
    with pytest.raises(mpg.UnimplementedError, match=r"pip install .minari\[hdf5\]."):
        datasets.to_minari(d, "mpg/grid-v0")
