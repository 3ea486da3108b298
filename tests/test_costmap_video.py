"""The side-by-side video and frame strip of a fused sequence: a decodable MP4 with the
expected frame count and size, the GIF fallback, the strip PNG, pooling of large maps, the
video of a rendered sequence."""

import json

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image
from scenes import FRAMES, write_sequence

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io import video
from riskmap.costmap.io.video import (
    VIDEO_SIZE,
    FrameRenderer,
    VideoError,
    write_frame_strip,
    write_video,
)
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.drive import fuse_drive
from riskmap.costmap.types import CostmapFrame, Human, RobotPose


def walk(n=5, rolling=False):
    """Frames of a robot driving past a wall, a pallet and a walking person."""
    params = CostmapParams()
    out = []
    for k in range(n):
        shift = 0.05 * k if rolling else 0.0
        grid = GridSpec(100, 80, 0.05, -2.5 + shift, -2.0)
        obs = ObstacleGrid.empty(grid)
        obs.add_points("static", np.array([[1.0, y] for y in np.arange(-1.5, 1.5, 0.025)]))
        obs.add_points("dynamic", np.array([[-1.0, 1.0], [-0.95, 1.0]]))
        hx = -1.0 + 0.2 * k
        obs.add_points("human", np.array([[hx, -1.0]]))
        people = (Human(hx, -1.0, 2.0, 0.0, track_id=4),)
        robot = (-2.0 + 0.2 * k, 0.0, 0.1 * k)
        if k % 2:  # poses as RobotPose objects too (the fusion's)
            robot = RobotPose(*robot)
        out.append(CostmapFrame(0.1 * k, grid, semantic_costmap(obs, params, list(people)),
                                classic_costmap(obs, params), robot, people, obs))
    return out, params


def test_mp4_decodes_with_the_frame_count_and_size(tmp_path):
    frames, params = walk(6)
    path = write_video(tmp_path / "walk.mp4", frames, fps=10, size=(330, 200), params=params)
    assert path == tmp_path / "walk.mp4"
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        assert reader.count_frames() == 6
        assert tuple(reader.get_meta_data()["size"]) == (320, 192)  # multiples of 16
        assert reader.get_meta_data()["fps"] == pytest.approx(10)
        decoded = [reader.get_data(i) for i in range(6)]
    finally:
        reader.close()
    renderer = FrameRenderer((330, 200), params)
    try:
        drawn = [renderer.render(f) for f in frames]
    finally:
        renderer.close()
    for d, r in zip(decoded, drawn):
        assert d.shape == r.shape == (192, 320, 3)
        # the decoded video is the drawn frame up to H.264's loss
        assert np.abs(d.astype(int) - r.astype(int)).mean() < 6
    assert np.abs(drawn[0].astype(int) - drawn[-1].astype(int)).mean() > 1  # it moves
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"]  # no temp left


def test_panels_show_the_costs_the_path_and_the_track():
    frames, params = walk(3)
    r = FrameRenderer((640, 400), params)
    try:
        for f in frames:
            r.render(f)
        semantic, classic = r._panels[1], r._panels[0]
        assert len(r.history.path) == 3 and len(r.history.tracks[4]) == 3
        path_x, _ = semantic.path.get_data()
        assert list(path_x) == pytest.approx([-2.0, -1.8, -1.6])
        assert len(semantic.tracks.get_segments()) == 1
        img = semantic.image.get_array()
        assert img.shape[:2] == frames[-1].grid.shape
        # the semantic and classic panels differ: class margins vs one margin
        assert not np.array_equal(img, classic.image.get_array())
    finally:
        r.close()


def _has_metre_axes_and_a_cost_colour_bar(fig, panels):
    for ax in panels:
        assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
        assert ax.get_xticklabels()  # tick labels in metres (the world extent)
    bars = [a for a in fig.axes if a.get_ylabel() == video.COST_LABEL]
    assert len(bars) == 1
    lo, hi = bars[0].get_ylim()
    assert (lo, hi) == (0, 252)


def test_video_and_strip_have_metre_axes_and_a_colour_bar():
    frames, params = walk(3)
    r = FrameRenderer((640, 400), params)
    try:
        r.render(frames[0])
        _has_metre_axes_and_a_cost_colour_bar(r.fig, r.axes)
    finally:
        r.close()
    fig = video.strip_figure(frames, count=2, params=params)
    try:
        _has_metre_axes_and_a_cost_colour_bar(fig, fig.axes[:4])
    finally:
        video.plt.close(fig)


def test_gif_when_no_encoder(tmp_path, monkeypatch):
    monkeypatch.setattr(video, "video_encoder", lambda: None)
    frames, params = walk(4, rolling=True)
    path = write_video(tmp_path / "walk.mp4", frames, size=(320, 192), params=params)
    assert path == tmp_path / "walk.gif"
    with Image.open(path) as im:
        assert im.n_frames == 4
        assert im.size == (320, 192)


def test_frame_strip_png(tmp_path):
    frames, params = walk(7)
    path = write_frame_strip(tmp_path / "strip.png", frames, count=3, params=params,
                             title="walk")
    with Image.open(path) as im:
        w, h = im.size
    assert w > h > 0  # three columns, two rows
    with pytest.raises(VideoError, match="no frames"):
        write_frame_strip(tmp_path / "empty.png", [])


def test_bad_frame_is_refused_and_leaves_no_file(tmp_path):
    frames, params = walk(2)
    bad = CostmapFrame(0.2, frames[0].grid, frames[0].semantic[:-1], frames[0].classic)
    with pytest.raises(VideoError, match="frame 2: semantic must be uint8"):
        write_video(tmp_path / "bad.mp4", frames + [bad], size=(320, 192))
    with pytest.raises(VideoError, match="no frames"):
        write_video(tmp_path / "empty.mp4", [], size=(320, 192))
    with pytest.raises(VideoError, match=r"walk.avi: name it .mp4 \(H.264\) or .gif"):
        write_video(tmp_path / "walk.avi", frames)
    assert not any(tmp_path.iterdir())


def test_pooling_keeps_thin_obstacles_and_unknown_only_where_all_unknown():
    costs = np.full((8, 8), 255, np.uint8)
    costs[0, 0] = 0
    costs[5, 6] = 254
    pooled = video._pool(costs, 4)
    assert pooled.tolist() == [[0, 255], [255, 254]]


def test_sequence_video_of_a_rendered_walk(tmp_path):
    # The synthetic walk of the sequence tests: a rack, a lift truck that moves, a person.
    raw, frames = write_sequence(tmp_path / "raw" / "layout_0000"), FRAMES
    out = fuse_drive(CostmapParams(), tmp_path, sequence=raw.parent, name="walk",
                     video=str(tmp_path / "walk.mp4"), strip=str(tmp_path / "strip.png"),
                     strip_count=3)
    assert out["video"] == tmp_path / "walk.mp4"
    reader = imageio.get_reader(out["video"], format="FFMPEG")
    try:
        assert reader.count_frames() == frames
        assert tuple(reader.get_meta_data()["size"]) == VIDEO_SIZE
    finally:
        reader.close()
    with Image.open(out["strip"]) as im:
        assert im.size[0] > im.size[1]
    tracking = json.loads(out["fusion_json"].read_text())["tracking_velocity_error"]
    assert tracking["samples"] == frames - 1 and tracking["mean_mps"] < 0.1
