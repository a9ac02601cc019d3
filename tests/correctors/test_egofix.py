"""EgoFix corrector: its features (frame, position classes, range and bearing), what it keeps,
its loss, the equivariance its ego frame promises, and that it can learn a camera-frame bias."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from t2fpv_bench.batch import SceneBatch, TrainingBatch
from t2fpv_bench.correctors.egofix import DEFAULT_INPUTS, EgoFix, parse_inputs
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


@pytest.mark.parametrize("inputs, width", [("track", 8 * 6), ("track+ego", 8 * 10),
                                           ("track+ego+geometry", 8 * 13),
                                           ("geometry+track", 8 * 9), ("track+motion", 8 * 6 + 8),
                                           ("track+det_heading", 8 * 8),
                                           ("track+shape", 8 * 8),
                                           (DEFAULT_INPUTS, 8 * 17 + 8)])
def test_parameter_count_follows_the_inputs(inputs: str, width: int) -> None:
    # catches a feature group that is computed but never fed to the network (or fed twice)
    assert count_parameters(EgoFix(inputs=inputs)) == _mlp_parameters([width, 128, 128, 16])
    batch, hist = _setup()
    assert EgoFix(inputs=inputs).features(batch, hist)[0].shape[1] == width
    assert count_parameters(EgoFix()) == 37_648
    assert count_parameters(EgoFix(inputs="track+ego+geometry")) == 32_528  # version 1


@pytest.mark.parametrize("opts", [{}, {"replace": "all"}, {"output": "absolute"}, {"e2e": True},
                                  {"inputs": "track"}, {"inputs": "track+ego"},
                                  {"inputs": "track+ego+geometry", "mirror": False},
                                  {"inputs": "track+motion"}, {"inputs": "track+det_heading"},
                                  {"inputs": "track+shape"},
                                  {"mirror": False}, {"stage": "separate"}])
def test_registered_and_conforms(opts: dict) -> None:
    assert load_plugin("corrector", "egofix") is EgoFix
    check_corrector(EgoFix(**opts))


def test_bad_options_are_refused() -> None:
    for opts in ({"inputs": "ego"}, {"inputs": "track+score"}, {"output": "anchored"},
                 {"replace": "some"}, {"hidden_size": 0}, {"e2e": "yes"},
                 {"inputs": "track+heading"}, {"mirror": "yes"}, {"stage": "apart"},
                 {"stage": "separate", "e2e": True}):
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
    steps 0, 1 and 6 missing (before first, between, after last), detected heading pi (world
    -x), and a known GT."""
    t = np.arange(8, dtype=np.float32)
    ego = np.stack([np.zeros(8), 0.5 * t], -1).astype(np.float32)
    det = np.stack([np.full(8, 2.0), 0.5 * t + 3.0], -1).astype(np.float32)
    valid = np.array([[True] * 8, [False, False, True, False, True, True, True, False]])
    obs = np.stack([ego, det])
    obs[~valid] = np.nan
    heading = np.where(valid, np.float32(math.pi / 2), np.nan).astype(np.float32)
    heading[1] = np.where(valid[1], np.float32(math.pi), np.nan)
    gt = np.stack([ego, det + np.float32(0.3)])
    return TrainingBatch(obs=obs, valid=valid, heading=heading,
                         is_ego=np.array([True, False]), scene_start=np.array([0, 2]),
                         gt_hist=gt, gt_fut=np.zeros((2, 12, 2), np.float32)).to_torch()


def test_features_on_a_hand_made_scene() -> None:
    batch = _hand_batch()
    hist = torch.as_tensor(filled_history(batch.to_numpy()))
    feats, origin, rot = EgoFix(inputs="track+ego+geometry").features(batch, hist)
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


def test_default_layout_and_the_version_2_features() -> None:
    # catches the version-1 columns moved by the new groups, the first/last observed pairs
    # swapped or taken from the wrong steps, velocities not per step, the detector's heading
    # taken in world axes instead of relative to the frame, or kept where the point is missing,
    # the shape anchored at another point than the last observed one, or scaled
    batch = _hand_batch()
    obs, valid, heading = batch.obs.clone(), batch.valid.clone(), batch.heading.clone()
    obs[1, 6, 1] += 0.4  # the last observed point moves on to (2, 6.4)
    obs[1, 5], valid[1, 5], heading[1, 5] = float("nan"), False, float("nan")
    batch = replace(batch, obs=obs, valid=valid, heading=heading)  # observed at 2, 4, 6
    hist = torch.as_tensor(filled_history(batch.to_numpy()))
    old = EgoFix(inputs="track+ego+geometry").features(batch, hist)[0].view(2, 8, 13)
    feats = EgoFix().features(batch, hist)[0]
    assert feats.shape == (2, 8 * 17 + 8)
    per_step, row = feats[1, :136].view(8, 17), feats[1, 136:]
    torch.testing.assert_close(per_step[:, :13], old[1])
    # detected heading pi, frame angle pi/2: relative +pi/2, only where observed
    seen = torch.tensor([0, 0, 1, 0, 1, 0, 1, 0], dtype=torch.float32)
    torch.testing.assert_close(per_step[:, 13], torch.zeros(8), atol=1e-6, rtol=0)
    torch.testing.assert_close(per_step[:, 14], seen)
    # the filled points relative to the last observed one (2.9, -2), in metres
    shape = torch.tensor([-3.4, -2.9, -2.4, -1.9, -1.4, -0.7, 0.0, 0.7])
    torch.testing.assert_close(per_step[:, 15], shape)
    torch.testing.assert_close(per_step[:, 16], torch.zeros(8), atol=1e-6, rtol=0)
    # observed at 2, 4, 6: frame points (0.5, -2), (1.5, -2), (2.9, -2) metres
    expected = torch.tensor([0.5, 0.0,  # first two observed: 1 m over 2 steps
                             0.7, 0.0,  # last two observed: 1.4 m over 2 steps
                             0.1, -0.4, 0.58, -0.4])  # first, last observed point / 5 m
    torch.testing.assert_close(row, expected)


def _mirror_world(batch: SceneBatch, hist: torch.Tensor):
    """The scene reflected about the world's x axis (y -> -y, headings negated)."""
    fy = torch.tensor([1.0, -1.0], dtype=hist.dtype)
    cls = type(batch)
    extra = ({"gt_hist": batch.gt_hist * fy, "gt_fut": batch.gt_fut * fy}
             if isinstance(batch, TrainingBatch) else {})
    return cls(obs=batch.obs * fy, valid=batch.valid, heading=-batch.heading,
               is_ego=batch.is_ego, scene_start=batch.scene_start, **extra), hist * fy, fy


@pytest.mark.parametrize("output", ["residual", "absolute"])
def test_a_flipped_row_sees_and_returns_the_mirror_image_of_its_scene(output: str) -> None:
    # catches a lateral coordinate or an angle that the flip leaves unmirrored (the detector's
    # heading, the bearing, the ego's heading, the end velocities), and an output that is not
    # mirrored back into the world before it is scored
    torch.manual_seed(0)
    batch, hist = _setup()
    batch = batch.to_torch(dtype=torch.float64)
    hist = hist.double()
    model = EgoFix(output=output).double()
    flip = -torch.ones(batch.num_agents, dtype=torch.float64)
    mirrored, mirrored_hist, fy = _mirror_world(batch, hist)
    torch.testing.assert_close(model.features(batch, hist, flip)[0],
                               model.features(mirrored, mirrored_hist)[0], rtol=1e-9,
                               atol=1e-9)
    assert not torch.allclose(model.features(batch, hist, flip)[0],
                              model.features(batch, hist)[0])
    with torch.no_grad():
        out = model._corrected(batch, hist, flip)[0]
        out_mirrored = model._corrected(mirrored, mirrored_hist)[0]
    torch.testing.assert_close(out, out_mirrored * fy, rtol=1e-9, atol=1e-9)


def test_mirroring_happens_only_in_training_loss_and_only_with_the_option() -> None:
    # catches mirroring at inference (correct(), or loss() in eval mode, e.g. the harness's
    # val_loss selection), the option ignored, or a flip drawn per point instead of per row
    batch, hist = _setup()
    torch.manual_seed(0)
    model = EgoFix()
    with torch.no_grad():
        plain = model._corrected(batch, hist)[0]
    model.train()
    torch.testing.assert_close(model.correct(batch, hist), plain, rtol=0, atol=0)
    model.eval()
    torch.testing.assert_close(model.loss(batch, hist)[1], plain, rtol=0, atol=0)
    model.train()
    model.mirror = False
    torch.testing.assert_close(model.loss(batch, hist)[1], plain, rtol=0, atol=0)
    model.mirror = True
    torch.manual_seed(5)
    _, out = model.loss(batch, hist)
    torch.manual_seed(5)
    flip = torch.where(torch.rand(batch.num_agents) < 0.5, -1.0, 1.0)
    assert (flip < 0).any() and (flip > 0).any()
    with torch.no_grad():
        torch.testing.assert_close(out, model._corrected(batch, hist, flip)[0])
    det_missing = ~batch.valid.bool() & ~batch.is_ego.bool()[:, None]
    assert not torch.allclose(out[det_missing], plain[det_missing])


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


def _held_out_errors(train: tuple[TrainingBatch, torch.Tensor],
                     test: tuple[TrainingBatch, torch.Tensor],
                     inputs: tuple[str, ...]) -> dict[str, float]:
    """Per input set: an EgoFix (hidden 32) trained 150 Adam steps at 1e-2 on ``train``
    (batch, filled history), then its loss on ``test`` in evaluation mode."""
    errors = {}
    for name in inputs:
        torch.manual_seed(0)
        model = EgoFix(inputs=name, hidden_size=32)
        opt = torch.optim.Adam(model.parameters(), lr=1e-2)
        model.train()
        for _ in range(150):
            opt.zero_grad()
            loss, _ = model.loss(*train)
            loss.backward()
            opt.step()
        model.eval()
        with torch.no_grad():
            errors[name] = float(model.loss(*test)[0])
    return errors


def test_learns_a_bias_in_the_camera_frame() -> None:
    # only a model that sees the ego's pose can learn the bias on held-out scenes (catches the
    # ego group fed in the wrong frame, or a residual that does not start from the fill)
    errors = _held_out_errors(_biased_batch(3), _biased_batch(4), ("track", "track+ego"))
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


def _heading_biased_batch(seed: int) -> tuple[TrainingBatch, torch.Tensor]:
    """GT = fill + 0.6 m along the detector's heading of the row on its missing points, with a
    random heading per detection row (so only that heading tells the direction)."""
    batch = make_batch(num_scenes=32, agents_per_scene=4, missing_rate=0.5, training=True,
                       seed=seed)
    tb = batch.to_torch()
    hist = torch.as_tensor(filled_history(batch))
    ego = tb.is_ego.bool()
    look = torch.rand(tb.num_agents, generator=torch.Generator().manual_seed(seed)) * 6.2832
    valid = tb.valid.bool()
    heading = torch.where(ego[:, None], tb.heading,
                          torch.where(valid, look[:, None], torch.tensor(float("nan"))))
    bias = 0.6 * torch.stack([torch.cos(look), torch.sin(look)], -1)[:, None]
    gt = torch.where(valid[..., None] | ego[:, None, None], hist, hist + bias)
    return TrainingBatch(obs=tb.obs, valid=tb.valid, heading=heading, is_ego=tb.is_ego,
                         scene_start=tb.scene_start, gt_hist=gt, gt_fut=tb.gt_fut), hist


def test_learns_a_bias_along_the_detected_heading() -> None:
    # only a model given the detector's heading learns it on held-out scenes (catches the
    # heading left out of the input, fed in world axes instead of relative to the frame, or
    # not mirrored with the frame during training)
    errors = _held_out_errors(_heading_biased_batch(3), _heading_biased_batch(4),
                              ("track+ego", "track+ego+det_heading"))
    assert errors["track+ego+det_heading"] < 0.25 and errors["track+ego"] > 0.45, errors


def test_stage_separate_trains_alone_under_its_own_spec_and_joint_reads_as_before(
        tiny_ds, tmp_path) -> None:
    from t2fpv_bench.runs import RunConfig, run
    from t2fpv_bench.training.profiles import get_profile

    # Catches: the default's recorded config changed (records made before the option would
    # read as another method), the option not reaching the run's stages.
    assert "stage" not in EgoFix().get_config() and not EgoFix().trains_separately
    assert EgoFix(stage="separate").get_config()["stage"] == "separate"
    assert EgoFix(stage="separate").trains_separately
    cfg = RunConfig(imputer="linear", predictor="tests.support:TinyPredictor",
                    corrector="egofix", corrector_options={"stage": "separate"},
                    dataset=tiny_ds, out=tmp_path / "r", profile="smoke", folds=["eth"],
                    progress=False)
    fold = run(cfg)["folds"]["eth"]
    stage = fold["training"]["corrector_stage"]
    # Catches: EgoFix trained in the predictor's stage at the predictor's rate (one optimiser
    # for both), instead of first, alone, at its own.
    own = get_profile("smoke").stage_settings(EgoFix.training_spec, "egofix")
    assert stage["epochs"][0]["lr"] == pytest.approx(own.lr)
    assert set(fold["training"]["epochs"][0]["train_losses"]) == {"predictor 'tiny'"}
