"""EgoFix corrector: its features (frame, position classes, range and bearing), what it keeps,
its loss, the equivariance its ego frame promises, and that it can learn a camera-frame bias."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t2fpv_bench.batch import SceneBatch, TrainingBatch
from t2fpv_bench.correctors.egofix import EgoFix, parse_inputs
from t2fpv_bench.nn import count_parameters
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.testing import check_corrector, filled_history, make_batch


def _setup(seed: int = 0, missing_rate: float = 0.4):
    batch = make_batch(num_scenes=3, agents_per_scene=4, missing_rate=missing_rate,
                       training=True, seed=seed)
    hist = torch.as_tensor(filled_history(batch))
    return batch.to_torch(), hist


def _mlp_parameters(sizes: list[int]) -> int:
    lin = sum(i * o + o for i, o in zip(sizes[:-1], sizes[1:], strict=True))
    return lin + sum(2 * n for n in sizes[1:-1])  # LayerNorm after every hidden layer


@pytest.mark.parametrize("inputs, width", [("track", 6), ("track+ego", 10),
                                           ("track+ego+geometry", 13), ("geometry+track", 9)])
def test_parameter_count_follows_the_inputs(inputs: str, width: int) -> None:
    # catches a feature group that is computed but never fed to the network (or fed twice)
    assert count_parameters(EgoFix(inputs=inputs)) == _mlp_parameters([8 * width, 128, 128, 16])
    assert count_parameters(EgoFix()) == 32_528


@pytest.mark.parametrize("opts", [{}, {"replace": "all"}, {"output": "absolute"}, {"e2e": True},
                                  {"inputs": "track"}, {"inputs": "track+ego"}])
def test_registered_and_conforms(opts: dict) -> None:
    assert load_plugin("corrector", "egofix") is EgoFix
    check_corrector(EgoFix(**opts))


def test_bad_options_are_refused() -> None:
    for opts in ({"inputs": "ego"}, {"inputs": "track+score"}, {"output": "anchored"},
                 {"replace": "some"}, {"hidden_size": 0}, {"e2e": "yes"}):
        with pytest.raises(ValueError, match="EgoFix"):
            EgoFix(**opts)
    assert parse_inputs("geometry + track") == ("track", "geometry")


def test_replace_missing_keeps_observed_and_ego_all_changes_observed() -> None:
    torch.manual_seed(0)
    batch, hist = _setup()
    valid, ego = batch.valid.bool(), batch.is_ego.bool()
    out = EgoFix().correct(batch, hist)
    assert torch.equal(out[valid], hist[valid])
    assert torch.equal(out[ego], hist[ego])
    assert not torch.equal(out[~valid], hist[~valid])  # untrained: it moves missing points
    fix_all = EgoFix(replace="all")
    assert fix_all.keeps_observed is False and EgoFix().keeps_observed is True
    out_all = fix_all.correct(batch, hist)
    det_obs = valid & ~ego[:, None]
    assert not torch.equal(out_all[det_obs], hist[det_obs])
    assert torch.equal(out_all[ego], hist[ego])


def _hand_batch() -> TrainingBatch:
    """One scene: an ego at the origin walking along +y (heading pi/2), one detection row with
    steps 0, 1 and 6 missing (before first, between, after last) and a known GT."""
    t = np.arange(8, dtype=np.float32)
    ego = np.stack([np.zeros(8), 0.5 * t], -1).astype(np.float32)
    det = np.stack([np.full(8, 2.0), 0.5 * t + 3.0], -1).astype(np.float32)
    valid = np.array([[True] * 8, [False, False, True, False, True, True, True, False]])
    obs = np.stack([ego, det])
    obs[~valid] = np.nan
    heading = np.where(valid, np.float32(math.pi / 2), np.nan).astype(np.float32)
    gt = np.stack([ego, det + np.float32(0.3)])
    return TrainingBatch(obs=obs, valid=valid, heading=heading,
                         is_ego=np.array([True, False]), scene_start=np.array([0, 2]),
                         gt_hist=gt, gt_fut=np.zeros((2, 12, 2), np.float32)).to_torch()


def test_features_on_a_hand_made_scene() -> None:
    batch = _hand_batch()
    hist = torch.as_tensor(filled_history(batch.to_numpy()))
    feats, origin, rot = EgoFix().features(batch, hist)
    f = feats.view(2, 8, 13)[1]  # the detection row
    # the frame: the ego's last position (0, 3.5), x along its heading (world +y)
    torch.testing.assert_close(origin[1], torch.tensor([0.0, 3.5]))
    torch.testing.assert_close(rot[1], torch.tensor([0.0, 1.0]), atol=1e-7, rtol=0)
    # world (2, 0.5 t + 3) -> forward 0.5 t - 0.5, left -2; scaled by 5 m
    t = torch.arange(8.0)
    torch.testing.assert_close(f[:, 0], (0.5 * t - 0.5) / 5)
    torch.testing.assert_close(f[:, 1], torch.full((8,), -0.4))
    assert f[:, 2].tolist() == [0, 0, 1, 0, 1, 1, 1, 0]  # valid
    assert f[:, 3].tolist() == [1, 1, 0, 0, 0, 0, 0, 0]  # before the first observed
    assert f[:, 4].tolist() == [0, 0, 0, 1, 0, 0, 0, 0]  # between observed points
    assert f[:, 5].tolist() == [0, 0, 0, 0, 0, 0, 0, 1]  # after the last observed
    # the ego's own history in the frame: forward 0.5 t - 3.5, left 0; heading relative 0
    torch.testing.assert_close(f[:, 6], (0.5 * t - 3.5) / 5)
    torch.testing.assert_close(f[:, 7], torch.zeros(8), atol=1e-6, rtol=0)
    torch.testing.assert_close(f[:, 8], torch.ones(8))
    torch.testing.assert_close(f[:, 9], torch.zeros(8), atol=1e-6, rtol=0)
    # range and bearing from the ego's camera: the point is 3 m ahead, 2 m to the right
    torch.testing.assert_close(f[:, 10], torch.full((8,), math.sqrt(13) / 5))
    torch.testing.assert_close(f[:, 11], torch.full((8,), 3 / math.sqrt(13)))
    torch.testing.assert_close(f[:, 12], torch.full((8,), -2 / math.sqrt(13)))


def test_loss_is_the_mean_distance_over_replaced_points() -> None:
    torch.manual_seed(0)
    batch = _hand_batch()
    hist = torch.as_tensor(filled_history(batch.to_numpy()))
    model = EgoFix()
    loss, out = model.loss(batch, hist)
    missing = ~batch.valid[1]
    expected = (out[1][missing] - batch.gt_hist[1][missing]).norm(dim=-1).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-5, atol=1e-6)
    assert loss.requires_grad and not out.requires_grad  # detached unless e2e
    loss_e2e, out_e2e = EgoFix(e2e=True).loss(batch, hist)
    assert loss_e2e.requires_grad and out_e2e.requires_grad


def _rigid(batch: SceneBatch, hist: torch.Tensor, angle: float, shift: tuple[float, float]):
    c, s = math.cos(angle), math.sin(angle)
    r = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    move = lambda xy: xy @ r.T + torch.tensor(shift, dtype=torch.float64)  # noqa: E731
    moved = SceneBatch(obs=move(batch.obs), valid=batch.valid, heading=batch.heading + angle,
                       is_ego=batch.is_ego, scene_start=batch.scene_start)
    return moved, move(hist), move


@pytest.mark.parametrize("output", ["residual", "absolute"])
def test_ego_frame_makes_it_equivariant_to_moving_the_world(output: str) -> None:
    # catches a feature (or the output) left in world coordinates
    torch.manual_seed(0)
    batch, hist = _setup()
    model = EgoFix(output=output).double()
    b64 = SceneBatch(obs=batch.obs.double(), valid=batch.valid, heading=batch.heading.double(),
                     is_ego=batch.is_ego, scene_start=batch.scene_start)
    out = model.correct(b64, hist.double())
    moved, moved_hist, move = _rigid(b64, hist.double(), 0.7, (30.0, -12.0))
    torch.testing.assert_close(model.correct(moved, moved_hist), move(out), rtol=1e-9,
                               atol=1e-9)


def test_track_only_sees_no_ego_pose() -> None:
    # without "ego", the frame is the row's own: moving the ego alone changes nothing
    torch.manual_seed(0)
    batch, hist = _setup()
    model = EgoFix(inputs="track")
    ego = batch.is_ego.bool()
    moved_hist = hist.clone()
    moved_hist[ego] += 5.0
    obs = batch.obs.clone()
    obs[ego] += 5.0
    moved = SceneBatch(obs=obs, valid=batch.valid, heading=batch.heading + ego[:, None] * 1.0,
                       is_ego=batch.is_ego, scene_start=batch.scene_start)
    a, b = model.correct(batch, hist), model.correct(moved, moved_hist)
    torch.testing.assert_close(a[~ego], b[~ego])
    torch.manual_seed(0)
    full = EgoFix()  # with the ego's pose, moving the ego moves the correction
    assert not torch.allclose(full.correct(batch, hist)[~ego],
                              full.correct(moved, moved_hist)[~ego])


def _biased_batch(seed: int) -> tuple[TrainingBatch, torch.Tensor]:
    """GT = fill + 0.6 m along the ego's viewing direction on missing points, with the egos'
    headings drawn at random (so nothing but the ego's pose tells the direction)."""
    batch = make_batch(num_scenes=32, agents_per_scene=4, missing_rate=0.5, training=True,
                       seed=seed)
    tb = batch.to_torch()
    hist = torch.as_tensor(filled_history(batch))
    start = tb.scene_start
    ego_row = torch.repeat_interleave(start[:-1], start[1:] - start[:-1])
    ego = tb.is_ego.bool()
    look = torch.rand(len(start) - 1, generator=torch.Generator().manual_seed(seed)) * 6.2832
    heading = tb.heading.clone()
    heading[ego] = look[:, None].expand(-1, 8)
    view = heading[ego_row, -1]
    bias = 0.6 * torch.stack([torch.cos(view), torch.sin(view)], -1)[:, None]
    gt = torch.where(tb.valid[..., None] | ego[:, None, None], hist, hist + bias)
    return TrainingBatch(obs=tb.obs, valid=tb.valid, heading=heading, is_ego=tb.is_ego,
                         scene_start=tb.scene_start, gt_hist=gt, gt_fut=tb.gt_fut), hist


def test_learns_a_bias_in_the_camera_frame() -> None:
    # only a model that sees the ego's pose can learn the bias on held-out scenes (catches the
    # ego group fed in the wrong frame, or a residual that does not start from the fill)
    train, hist = _biased_batch(3)
    test, test_hist = _biased_batch(4)
    errors = {}
    for inputs in ("track", "track+ego"):
        torch.manual_seed(0)
        model = EgoFix(inputs=inputs, hidden_size=32)
        opt = torch.optim.Adam(model.parameters(), lr=1e-2)
        for _ in range(150):
            opt.zero_grad()
            loss, _ = model.loss(train, hist)
            loss.backward()
            opt.step()
        with torch.no_grad():
            errors[inputs] = float(model.loss(test, test_hist)[0])
    assert errors["track+ego"] < 0.25 and errors["track"] > 0.45, errors


def test_residual_output_is_anchored_at_the_fill_absolute_is_not() -> None:
    # with the last layer zeroed, "residual" returns the imputer's fill and "absolute" puts every
    # replaced point at the frame's origin (the ego's last position): catches the two swapped
    batch, hist = _setup()
    ego = batch.is_ego.bool()
    for output in ("residual", "absolute"):
        model = EgoFix(output=output)
        last = model.net[-1]
        torch.nn.init.zeros_(last.weight)
        torch.nn.init.zeros_(last.bias)
        out = model.correct(batch, hist)
        if output == "residual":
            torch.testing.assert_close(out, hist, rtol=0, atol=1e-5)
        else:
            start = batch.scene_start
            ego_row = torch.repeat_interleave(start[:-1], start[1:] - start[:-1])
            missing = ~batch.valid.bool() & ~ego[:, None]
            expected = hist[ego_row, -1][:, None].expand(-1, 8, -1)[missing]
            torch.testing.assert_close(out[missing], expected, rtol=0, atol=1e-5)
