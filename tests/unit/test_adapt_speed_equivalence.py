"""The ADAPT experiment's shortcuts give the bits of the work they skip."""

from __future__ import annotations

from devices.adapt_wrist.task_models import init_d_sweep, train_task_models


def test_the_sweep_at_factor_1_is_the_trained_model() -> None:
    # `init_d_sweep(..., shipped=)` takes the trained model for factor 1 instead of refitting:
    # that holds only while both fit the same recording with the same shuffles.
    model, _, heldout = train_task_models(seed=1)["jar"]
    refit = init_d_sweep("jar", (1.0,), seed=1)
    assert refit["fields"] == [model.fields.n_fields]
    assert refit["heldout_rms_nm"] == [heldout]
    assert init_d_sweep("jar", (1.0,), seed=1, shipped=model) == refit
