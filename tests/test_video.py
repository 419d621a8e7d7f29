"""mp4 replays: frame count and size, a spider in the picture, motion, and one sentence for what cannot be done."""

import sys

import numpy as np
import pytest

from spider_mjx import cli, runs
from spider_mjx.viz import video

av = pytest.importorskip("av")


def renderer_missing() -> str | None:
    try:
        video.check_available(64, 64)
    except video.VideoUnavailable as err:
        return str(err)
    return None


RENDERER_MISSING = renderer_missing()
needs_renderer = pytest.mark.skipif(RENDERER_MISSING is not None, reason=f"no offscreen renderer: {RENDERER_MISSING}")


def decoded(path):
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return stream.codec_context.name, [frame.to_ndarray(format="rgb24") for frame in container.decode(stream)]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "run"
    assert cli.main(["anneal", "--out", str(out), "--chains", "2", "--iterations", "2", "--chunk-size", "2",
                     "--duration-s", "0.3", "--warmup-s", "0", "--no-progress", "--rerun", "off",
                     "--validate-chains", "0"]) == 0
    return out


def test_frame_ticks_follow_simulated_time():
    ticks = video.frame_ticks(80, 0.01, fps=25)
    np.testing.assert_array_equal(ticks, np.arange(0, 80, 4))
    assert video.frame_ticks(80, 0.01, fps=1000).max() == 79


@needs_renderer
def test_pointmass_replay_writes_an_mp4_with_the_spider_in_it(run_dir, capsys):
    path = run_dir / "best.mp4"
    assert cli.main(["replay", str(run_dir), "--rerun", "off", "--mp4", str(path), "--width", "160",
                     "--height", "120", "--fps", "30"]) == 0
    assert f"wrote {path} (24 frames" in capsys.readouterr().out  # (0.5 s settle + 0.3 s) x 30 fps
    codec, frames = decoded(path)
    assert codec == "h264" and len(frames) == 24 and frames[0].shape == (120, 160, 3)
    # The camera looks at the cephalothorax: the centre is the brown body (r > b), not the blue-grey floor.
    centre = np.stack([f[56:64, 76:84].reshape(-1, 3).mean(0) for f in frames])
    assert np.all(centre[:, 0] > centre[:, 2] + 20)
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0  # the legs moved
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".") and p.name != runs.LOCK_FILE]  # no temporary file left


@needs_renderer
def test_rigid_replay_renders_the_mujoco_bodies(rigid_c, tmp_path):
    from spider_mjx.models.rigid import alternating_gait

    path = tmp_path / "rigid.mp4"
    # (0.5 s settle + 1 s warm-up + 0.2 s) x 20 fps
    assert video.write_mp4(path, rigid_c, rigid_c.trajectory(alternating_gait(), 0.2), width=96, height=64, fps=20) == 34
    codec, frames = decoded(path)
    assert len(frames) == 34 and frames[0].shape == (64, 96, 3)
    centre = np.stack([f[28:36, 44:52].reshape(-1, 3).mean(0) for f in frames]).astype(float)
    corner = np.stack([f[:6, :6].reshape(-1, 3).mean(0) for f in frames]).astype(float)
    # The centre is the brown cephalothorax (red above blue), the corner the blue-grey floor (blue above red).
    assert np.all(centre[:, 0] - centre[:, 2] > corner[:, 0] - corner[:, 2] + 20)
    assert np.all(centre[:, 0] > centre[:, 2]) and np.all(corner[:, 2] > corner[:, 0])


@pytest.mark.parametrize("flags, message", [
    (["--mp4", "out.avi"], "must name a .mp4 file"),
    (["--mp4", "missing/out.mp4"], "folder of --mp4 does not exist"),
    (["--mp4", "out.mp4", "--width", "161"], "--width must be an even number"),
    (["--mp4", "out.mp4", "--fps", "0"], "--fps must lie in"),
])
def test_bad_video_requests_are_one_sentence_and_write_nothing(run_dir, tmp_path, monkeypatch, capsys, flags, message):
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in run_dir.iterdir())
    assert cli.main(["replay", str(run_dir), "--rerun", "off", *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert sorted(p.name for p in run_dir.iterdir()) == before and not list(tmp_path.iterdir())


def test_missing_pyav_names_the_extra(run_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "av", None)
    assert cli.main(["replay", str(run_dir), "--rerun", "off", "--mp4", str(tmp_path / "a.mp4")]) == 2
    assert "pip install 'spider-mjx[video]'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_broken_renderer_is_one_sentence(run_dir, tmp_path, monkeypatch, capsys):
    import mujoco

    class NoContext:
        def __init__(self, *args, **kwargs):
            raise RuntimeError("no EGL display")

    monkeypatch.setattr(mujoco, "Renderer", NoContext)
    assert cli.main(["replay", str(run_dir), "--rerun", "off", "--mp4", str(tmp_path / "a.mp4")]) == 2
    assert "offscreen renderer does not work here" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
