"""SceneBatch / TrainingBatch: ground truth is unreachable at inference; scene selection."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from t2fpv_bench.batch import GroundTruthUnavailable, SceneBatch, TrainingBatch
from t2fpv_bench.testing import make_batch


def _training() -> TrainingBatch:
    batch = make_batch(4, (1, 4), 0.3, seed=5, training=True)
    assert isinstance(batch, TrainingBatch)
    return batch


@pytest.mark.parametrize("field", ["gt_hist", "gt_fut"])
def test_scene_batch_has_no_ground_truth(field: str) -> None:
    batch = make_batch(3, 3, 0.3, seed=0)
    with pytest.raises(GroundTruthUnavailable, match=f"{field} is ground truth"):
        getattr(batch, field)
    # it is an AttributeError, so generic introspection sees "no such attribute"
    assert getattr(batch, field, None) is None
    assert not hasattr(batch, field)


@pytest.mark.parametrize("field", ["gt_hist", "gt_fut"])
def test_inference_view_of_training_batch_hides_ground_truth(field: str) -> None:
    training = _training()
    assert getattr(training, field).shape[0] == training.num_agents
    view = training.inference()
    assert type(view) is SceneBatch
    with pytest.raises(GroundTruthUnavailable):
        getattr(view, field)
    with pytest.raises(GroundTruthUnavailable):
        getattr(view.to_torch(), field)
    np.testing.assert_array_equal(view.obs, training.obs)
    np.testing.assert_array_equal(view.scene_start, training.scene_start)


def test_other_missing_attributes_are_plain_attribute_errors() -> None:
    batch = make_batch(2, 2, 0.3, seed=0)
    with pytest.raises(AttributeError) as info:
        batch.no_such_field  # noqa: B018
    assert not isinstance(info.value, GroundTruthUnavailable)


def test_select_scenes_reorders_whole_scenes_with_ground_truth() -> None:
    training = _training()
    start = training.scene_start
    order = np.array([2, 0, 3])
    part = training.select_scenes(order)
    assert isinstance(part, TrainingBatch)
    rows = np.concatenate([np.arange(start[s], start[s + 1]) for s in order])
    np.testing.assert_array_equal(part.scene_start, np.concatenate([[0], np.cumsum(
        start[order + 1] - start[order])]))
    for name in ("obs", "valid", "heading", "is_ego", "gt_hist", "gt_fut"):
        np.testing.assert_array_equal(getattr(part, name), getattr(training, name)[rows])
    assert part.is_ego[part.scene_start[:-1]].all()
    assert part.is_ego.sum() == len(order)


def test_select_scenes_on_torch_batch_and_empty_selection() -> None:
    batch = make_batch(4, (1, 4), 0.3, seed=6)
    tb = batch.to_torch()
    assert tb.obs.dtype == torch.float32 and tb.valid.dtype == torch.bool
    part = tb.select_scenes(torch.tensor([3, 1]))
    ref = batch.select_scenes([3, 1])
    assert isinstance(part.obs, torch.Tensor) and isinstance(part.scene_start, torch.Tensor)
    np.testing.assert_array_equal(part.obs.numpy(), ref.obs)
    np.testing.assert_array_equal(part.scene_start.numpy(), ref.scene_start)
    empty = batch.select_scenes([])
    assert empty.num_agents == 0 and empty.num_scenes == 0
    with pytest.raises(IndexError):
        batch.select_scenes([4])


def test_scene_batch_converts_without_ground_truth_fields() -> None:
    # a TrainingBatch without GT (None) converts both ways, keeping None
    training = _training()
    bare = TrainingBatch(training.obs, training.valid, training.heading, training.is_ego,
                         training.scene_start)
    assert bare.to_torch().gt_fut is None
    assert bare.to_numpy().gt_hist is None
    assert bare.select_scenes([1]).gt_fut is None
    back = training.to_torch().to_numpy()
    np.testing.assert_array_equal(back.gt_fut, training.gt_fut)


def test_scene_index_matches_scene_start() -> None:
    batch = make_batch(5, (1, 4), 0.3, seed=7)
    idx = batch.scene_index
    counts = np.bincount(idx, minlength=batch.num_scenes)
    np.testing.assert_array_equal(counts, np.diff(batch.scene_start))
    assert isinstance(batch.to_torch().scene_index, torch.Tensor)
