"""Files read back are refused as unusable, never a traceback and never a hang (issue 38): JSON nested too
deep or holding a 5,000-digit integer, an .npz whose header declares 10^11 elements, a zip bomb, a FIFO named
like a checkpoint or an evaluation, and a learner checkpoint with boolean or integer weights. Each is
``files.StaleFile`` (the callers' "recompute it"), or the ValueError of ``agents.load_learner``."""
import io
import json
import os
import signal
import zipfile

import numpy as np
import pytest

import agents
import files


@pytest.fixture
def no_hang():
    """A guard, not a timing: a read that waits on a FIFO fails the test instead of hanging the suite."""
    def stuck(signum, frame):
        raise AssertionError("the read waited on a FIFO")
    previous = signal.signal(signal.SIGALRM, stuck)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _keyed_text(body: str) -> str:
    """A keyed JSON file of key 'k' whose field 'x' is ``body`` (raw JSON text), its checksum left out."""
    return '{"key": "k", "x": ' + body + "}"


@pytest.mark.parametrize("body,match", [
    ("[" * 100_000 + "]" * 100_000, "nested deeper than 64 levels"),     # was RecursionError
    ("[" * 200 + "]" * 200, "nested deeper than 64 levels"),             # parses, but deeper than any of ours
    ("1" * 5000, "an integer of 5,000 digits"),                          # was ValueError from int()
    ("-" + "9" * 101, "an integer of 101 digits"),
])
def test_json_too_deep_or_with_a_huge_integer_is_unusable(tmp_path, body, match):
    path = tmp_path / "log.json"
    path.write_text(_keyed_text(body))
    with pytest.raises(files.StaleFile, match=match):
        files.read_keyed_json(str(path), "k")
    with pytest.raises(files.StaleFile, match=match):
        files.read_json(str(path))


def test_json_within_the_bounds_reads_back(tmp_path):
    nested = 1
    for _ in range(files.MAX_JSON_DEPTH - 2):
        nested = [nested]
    content = {"deep": nested, "seed": 2**63 - 1, "negative": -(10 ** 99)}
    path = str(tmp_path / "ok.json")
    files.write_keyed_json(path, "k", content)
    assert files.read_keyed_json(path, "k") == content
    files.write_json(path, content)
    assert files.read_json(path) == content


def test_a_json_that_is_not_json_says_so(tmp_path):
    path = tmp_path / "bad.json"
    path.write_bytes(b"\xff\xfe not text")
    with pytest.raises(files.StaleFile, match="unreadable"):
        files.read_keyed_json(str(path), "k")
    path.write_text("{not json")
    with pytest.raises(files.StaleFile, match=r"unreadable \(JSONDecodeError"):
        files.read_json(str(path))
    with pytest.raises(FileNotFoundError):
        files.read_json(str(tmp_path / "missing.json"))


def _npz_declaring(path, shape, dtype="<f8", data=b"\0" * 8):
    """An .npz of one array whose .npy header declares ``shape`` while the member holds ``data``."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": dtype, "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("x.npy", header.getvalue() + data)          # the header writer writes the magic too


def test_an_npz_whose_header_declares_1e11_elements_is_refused_before_loading(tmp_path):
    """It ended the run in a MemoryError: NumPy allocated what the header declared."""
    path = str(tmp_path / "evaluation.npz")
    _npz_declaring(path, (10**11,))
    with pytest.raises(files.StaleFile, match=r"array 'x.npy' declares shape \(100000000000,\) of float64 "
                                              r"\(800,000,000,000 bytes\) but holds 8 bytes"):
        files.read_npz(path)
    with pytest.raises(files.StaleFile, match="declares shape"):
        files.load_keyed_npz(path, "k")
    with pytest.raises(ValueError, match=rf"{path}: not a readable learner checkpoint .*declares shape"):
        agents.load_learner(path)


def test_an_npz_larger_uncompressed_than_the_bound_is_refused_unopened(tmp_path):
    """A zip bomb: 8 GiB declared uncompressed in a file of a few hundred bytes."""
    path = str(tmp_path / "bomb.npz")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("x.npy", b"\0" * 1024)
        archive.filelist[0].file_size = 2**33          # what the central directory declares
    assert os.path.getsize(path) < 1000
    with pytest.raises(files.StaleFile, match=r"would take 8,589,934,592 bytes uncompressed, more than the "
                                              r"4,294,967,296 this program reads back \(a zip bomb"):
        files.read_npz(path)
    small = str(tmp_path / "zeros.npz")
    np.savez_compressed(small, x=np.zeros(2**18))       # 2 MiB of zeros, ~2 KB on disk
    with pytest.raises(files.StaleFile, match="more than the 1,048,576 this program reads back"):
        files.read_npz(small, max_bytes=2**20)
    np.testing.assert_array_equal(files.read_npz(small)["x"], np.zeros(2**18))


def test_an_npz_holding_python_objects_is_refused(tmp_path):
    path = str(tmp_path / "pickled.npz")
    np.savez(path, x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(files.StaleFile, match="holds Python objects"):
        files.read_npz(path)


@pytest.mark.parametrize("name", ["dmpo_main_seed0_abc.npz", "evaluation_hbp.npz",
                                  "dmpo_main_seed0_log.json"])
def test_a_fifo_named_like_a_file_read_back_is_refused_without_waiting(tmp_path, no_hang, name):
    """It hung the run until it was interrupted: open() waits for a writer."""
    path = str(tmp_path / name)
    os.mkfifo(path)
    with pytest.raises(files.StaleFile, match="a FIFO, not a file this program wrote"):
        files.open_regular(path)
    read = files.read_keyed_json if name.endswith(".json") else files.load_keyed_npz
    with pytest.raises(files.StaleFile, match="a FIFO"):
        read(path, "k")
    if name.endswith(".npz"):
        with pytest.raises(ValueError, match=rf"{path}: not a learner checkpoint \(a FIFO"):
            agents.load_learner(path)
    with pytest.raises(files.StaleFile, match="a folder"):
        files.read_npz(str(tmp_path))


def test_keyed_files_still_round_trip(tmp_path):
    arrays = {"w": np.arange(6.0).reshape(2, 3), "names": np.array(["a", "bc"]), "n": np.array(3)}
    path = str(tmp_path / "e.npz")
    files.save_keyed_npz(path, "k", arrays)
    back = files.load_keyed_npz(path, "k")
    assert back.keys() == arrays.keys()
    for key, value in arrays.items():
        np.testing.assert_array_equal(back[key], value)
        assert back[key].dtype == value.dtype


@pytest.mark.parametrize("dtype", [bool, np.int32])
def test_a_learner_checkpoint_with_weights_that_are_not_floating_point_is_refused(tmp_path, dtype):
    """Forged boolean weights loaded and acted: weights are floating point (Learner.save writes them so)."""
    learner = agents.make_learner("dmpo", 3, 2, seed=0, critic_hidden=(8,), policy_hidden=(8,))
    state = learner.state_dict()
    state["policy.W0"] = (state["policy.W0"] > 0).astype(dtype)
    path = str(tmp_path / "forged.npz")
    files.save_npz(path, state)
    with pytest.raises(ValueError, match=rf"policy\.W0 has dtype {np.dtype(dtype)}, needs real numbers "
                                         r"\(floating point\)"):
        agents.load_learner(path)
    files.save_npz(path, learner.state_dict())
    np.testing.assert_array_equal(agents.load_learner(path).policy.params["W0"], learner.policy.params["W0"])


@pytest.mark.parametrize("key,text", [("config", "[" * 100_000), ("rng", "[" * 100_000),
                                      ("config", '{"batch_size": ' + "1" * 5000 + "}")])
def test_a_learner_checkpoint_with_unbounded_json_is_refused(tmp_path, key, text):
    """The config and the RNG state are JSON in the checkpoint: a RecursionError or int()'s ValueError
    before."""
    learner = agents.make_learner("dmpo", 3, 2, seed=0, critic_hidden=(8,), policy_hidden=(8,))
    state = dict(learner.state_dict(), **{key: np.array(text)})
    path = str(tmp_path / "deep.npz")
    files.save_npz(path, state)
    with pytest.raises(ValueError, match=rf"{key} is not a .*(nested deeper than 64|5,000 digits)"):
        agents.load_learner(path)
    assert json.loads(str(learner.state_dict()["config"]))["batch_size"] == 256


@pytest.mark.parametrize("version", [np.array("3"), np.array(3.7), np.array([3]), np.array(True)])
def test_a_format_version_that_is_not_an_integer_is_refused(tmp_path, version):
    """int() turned the string "3" and the float 3.7 into version 3."""
    learner = agents.make_learner("dmpo", 3, 2, seed=0, critic_hidden=(8,), policy_hidden=(8,))
    path = str(tmp_path / "forged.npz")
    files.save_npz(path, dict(learner.state_dict(), format_version=version))
    with pytest.raises(ValueError, match=r"its format_version is not an integer .*not a checkpoint this "
                                         r"program wrote"):
        agents.load_learner(path)
