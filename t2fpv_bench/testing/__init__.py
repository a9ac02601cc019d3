"""Conformance kit for plugins, in the spirit of scikit-learn's ``check_estimator``.

Use it from a plugin package's own tests::

    from t2fpv_bench.testing import check_predictor, parametrize_with_checks

    def test_my_predictor_conforms():
        check_predictor(MyPredictor)          # raises ConformanceError on the first failure

    @parametrize_with_checks([MyImputer, MyPredictor])
    def test_conformance(check):              # one pytest item per check
        check()

A class is instantiated with its default configuration (a ``torch.nn.Module`` under
``torch.manual_seed(0)``, untrained); an instance is used as it is.  Trainable plugins are
called in eval mode under ``torch.no_grad()`` with torch tensors (:meth:`SceneBatch.to_torch`),
other plugins with numpy arrays, exactly as the harness calls them.

Every check raises :class:`ConformanceError` (an ``AssertionError``) whose message starts with
the check's name and says what was expected.  The checks:

``metadata``            kind, name, version and a supported ``api_version`` are declared (the
                        last two by the plugin's class itself, not inherited)
``config_roundtrip``    ``type(p)(**p.get_config())`` has the same configuration
``no_ground_truth``     the plugin never asks an inference batch for ground truth, and its
                        output is the same when ground truth would be within reach
``output_shape``        [A, 8, 2] (imputer, corrector) or [A, K, 12, 2] (predictor, several K),
                        of the input's array type
``output_dtype``        a floating-point array
``output_finite``       no NaN or infinity (every missing point is filled)
``keeps_observed``      valid points unchanged, when the plugin declares ``keeps_observed``
``keeps_ego``           ego rows unchanged, when a corrector declares ``keeps_ego``
``absolute_positions``  predictor: the first predicted step starts near the last observed point
``no_input_mutation``   the batch and the history are left as they were
``deterministic``       the same input (and seed) gives the same output
``scene_permutation``   permuting the scenes of a batch permutes the output rows
``scene_independence``  a scene's output does not depend on the other scenes in its batch:
                        identical when only the other scenes' content changes (same layout,
                        same seed), and the same for a subset of the scenes
``ego_only_scenes``     scenes that hold only their ego
``three_valid_points``  detection tracks with only 3 valid points (the dataset minimum)
``training_spec``       a ``TrainingSpec`` within its own budget; a torch plugin's ``loss()`` is a
                        finite scalar with a gradient, ``on_epoch_start`` runs

Stochastic predictors cannot be exactly permutation-equivariant (the noise drawn for a row
moves with the row), so for them the two permutation checks compare each agent's sample mean
over many samples against the sample spread instead of the samples themselves; the exact half
of ``scene_independence`` catches the small cross-scene leaks that comparison cannot see.
"""

from t2fpv_bench.testing.batches import filled_history, make_batch, replace_scenes
from t2fpv_bench.testing.checks import CHECK_NAMES
from t2fpv_bench.testing.kit import (
    CheckResult,
    builtin_plugins,
    check_corrector,
    check_imputer,
    check_plugin,
    check_predictor,
    expected_failures,
    iter_checks,
    parametrize_builtins,
    parametrize_with_checks,
    run_checks,
)
from t2fpv_bench.testing.subject import Check, ConformanceError

__all__ = ["CHECK_NAMES", "Check", "CheckResult", "ConformanceError", "builtin_plugins",
           "check_corrector", "check_imputer", "check_plugin", "check_predictor",
           "expected_failures", "filled_history", "iter_checks", "make_batch",
           "parametrize_builtins", "parametrize_with_checks", "replace_scenes", "run_checks",
           *(f"check_{n}" for n in sorted({n for v in CHECK_NAMES.values() for n in v}))]

from t2fpv_bench.testing.checks import *  # noqa: E402,F403  (the public check_<name> functions)
