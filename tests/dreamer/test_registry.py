import pytest

from dreamer import config as configuration
from dreamer import registry


def test_every_variant_has_its_block_and_a_loadable_agent_and_trainer():
    blocks = configuration.load_blocks()
    for variant in registry.VARIANT_TABLE:
        assert variant.name in blocks, variant.name
        assert callable(registry.load(variant.agent))
        trainer = registry.trainer_module(variant.name)
        assert hasattr(trainer, "eval_rule")
        assert variant.family in registry.FAMILIES


@pytest.mark.parametrize("variant", registry.PIXEL_VARIANTS)
def test_a_pixel_variant_composes_on_a_pixel_task(variant):
    config = configuration.compose(["defaults", "debug"], variant)
    assert config.task.startswith(registry.FAMILIES["pixel"].task_prefix)


@pytest.mark.parametrize("variant", registry.STATE_VARIANTS)
def test_a_state_variant_composes_on_its_default_state_task(variant):
    config = configuration.compose(["defaults", "debug"], variant)
    assert registry.family_of(config.task).name == "state"
    assert registry.VARIANTS[variant].simulator == (config.variant in ("ae_sac", "noda_sac", "noda_sac_rk4"))


def test_a_variant_on_the_other_familys_task_is_refused_with_the_allowed_ones():
    with pytest.raises(configuration.ConfigError, match="variants for it: .*sac"):
        configuration.compose(["defaults"], "gru", {"task": "gym_hopper"})


def test_labels_come_from_the_table():
    assert registry.label("ode") == "NODA-Dreamer" and registry.label("sb3_sac") == "sb3_sac"
