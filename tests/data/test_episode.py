import h5py
import numpy as np
import pytest

from vil.data.episode import CODECS, EpisodeError, EpisodeReader, is_complete, write_episode


def _fake(T=12, H=24, W=32, seed=0):
    rng = np.random.default_rng(seed)
    # smooth images (like renders): per-frame gradients, so the lossy codec's error means something
    yy, xx = np.mgrid[0:H, 0:W]
    off = rng.uniform(0, 100, (T, 1, 1, 3))
    ims = (off + 3 * yy[None, ..., None] + 2 * xx[None, ..., None] * np.array([1, 0.5, 0.2])).clip(0, 255)
    ims = ims.astype(np.uint8)
    return dict(
        qpos=rng.normal(size=(T, 14)),
        qvel=rng.normal(size=(T, 14)),
        action=rng.normal(size=(T, 14)),
        images={"wrist": ims, "left": ims[:, ::-1].copy()},
        attrs={"seed": 5, "success": True, "cameras": {"left": {"fovy": 78.0}}},
        reward=rng.integers(0, 5, T),
    )


@pytest.mark.parametrize("codec", CODECS)
def test_round_trip(tmp_path, codec):
    ep = _fake()
    p = write_episode(tmp_path / "episode_0.hdf5", codec=codec, **ep)
    with EpisodeReader(p) as r:
        assert len(r) == 12 and sorted(r.cameras) == ["left", "wrist"]
        np.testing.assert_array_equal(r.qpos, ep["qpos"])
        np.testing.assert_array_equal(r.action, ep["action"])
        assert r.attrs["seed"] == 5 and r.attrs["cameras"]["left"]["fovy"] == 78.0
        frame = r.images("left")[7]
        assert frame.shape == (24, 32, 3) and frame.dtype == np.uint8
        err = np.abs(frame.astype(int) - ep["images"]["left"][7]).mean()
        assert err == 0 if codec != "jpeg" else err < 4.0


def test_act_reader_layout(tmp_path):
    """A plain h5py reader written for ACT's layout sees (T, H, W, 3) uint8 frames."""
    p = write_episode(tmp_path / "episode_0.hdf5", **_fake())
    with h5py.File(p) as f:
        assert f.attrs["sim"]
        assert f["/observations/images/wrist"].shape == (12, 24, 32, 3)
        assert f["/observations/images/wrist"].dtype == np.uint8
        assert f["/action"].shape == (12, 14) and f["/observations/qpos"].shape == (12, 14)


def test_truncated_file_names_the_file(tmp_path):
    p = write_episode(tmp_path / "episode_3.hdf5", **_fake())
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(EpisodeError, match="episode_3.hdf5.*(truncated|corrupt)"):
        EpisodeReader(p)
    assert not is_complete(p)


@pytest.mark.parametrize("codec", CODECS)
def test_corrupt_frame_is_found_by_its_checksum(tmp_path, codec):
    p = write_episode(tmp_path / "episode_4.hdf5", codec=codec, **_fake())
    with h5py.File(p) as f:
        info = f["/observations/images/left"].id.get_chunk_info(5)  # frame 5's bytes on disk
    data = bytearray(p.read_bytes())
    for k in range(8):
        data[info.byte_offset + 16 + k] ^= 0xFF
    p.write_bytes(bytes(data))
    EpisodeReader(p).close()  # the fast check reads only the last frame
    with pytest.raises(EpisodeError, match="episode_4.hdf5: frame 5 of /observations/images/left is corrupt"):
        EpisodeReader(p, verify="full")
    with EpisodeReader(p) as r, pytest.raises(EpisodeError, match="frame 5"):
        r.images("left")[5]


def test_missing_complete_flag_and_missing_file(tmp_path):
    p = write_episode(tmp_path / "episode_5.hdf5", **_fake())
    with h5py.File(p, "a") as f:
        del f.attrs["complete"]
    with pytest.raises(EpisodeError, match="incomplete episode"):
        EpisodeReader(p)
    with pytest.raises(EpisodeError, match="no such episode file"):
        EpisodeReader(tmp_path / "episode_99.hdf5")


def test_bad_arguments(tmp_path):
    ep = _fake()
    with pytest.raises(ValueError, match="valid codecs"):
        write_episode(tmp_path / "e.hdf5", codec="png", **ep)
    ep["qpos"] = ep["qpos"][:5]
    with pytest.raises(ValueError, match="qpos has 5 steps"):
        write_episode(tmp_path / "e.hdf5", **ep)
    assert not list(tmp_path.iterdir())  # nothing left behind
