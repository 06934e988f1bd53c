"""The one place per model kind (models/registry.py) and per method family (planning/methods.py): the grammar
against an enumeration written out by hand, every kind reachable from the trainer, the loader and the planner,
and the benches' lists drawn from the registrations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSamplerConfig
from dexgrasp_system.models.registry import CHECKPOINT_NAMES, KINDS, MODEL_FAMILIES, RunSize, model_kind
from dexgrasp_system.planning.methods import (
    FAMILIES,
    METHODS,
    bench_methods,
    method_family,
    parse_method,
    suggest_method,
)

SOLVERS = ("ddim", "ddimt", "dpm", "dpmk", "unipc", "deis", "sde", "ddpms")


def _by_hand() -> set[str]:
    """DESIGN's grammar (and -pg, beyond it), written out: the partial-view bases, each with -cr; UniDexGrasp's
    two; the solvers on the DexSampler ones."""
    ffh = ["ffhnet", "ffhnet-esr1", "ffhnet-esr2"]
    bps = ["dexs-bps" + r for r in ("", "-esr1", "-esr2", "-egd", "-egd-esr1", "-egd-esr2", "-pg", "-pg-esr1",
                                    "-pg-esr2", "-egd-pg", "-egd-pg-esr1", "-egd-pg-esr2")]
    bases = ffh + ["dexs-pn2", "dexs-pn2-pg"] + bps
    with_cr = bases + [f"{m}-cr" for m in bases]
    solved = [f"{m}-{s}" for m in with_cr if m.startswith("dexs-") for s in SOLVERS]
    return set(with_cr) | {"unidexgrasp", "unidexgrasp-tta"} | set(solved)


def _name_of(spec) -> str:
    """A MethodSpec put back together by the grammar's order of suffixes."""
    return "".join([spec.family, "-egd" if spec.egd else "", "-pg" if spec.physics else "",
                    "" if spec.refinement == "none" else f"-{spec.refinement}",
                    "-tta" if spec.tta else "", "-cr" if spec.cloud_refine else "",
                    "" if spec.scheduler == "ddpm" else f"-{spec.scheduler}"])


def test_the_grammar_allows_exactly_the_names_written_out_and_parses_them_back():
    assert len(METHODS) == len(set(METHODS))
    assert set(METHODS) == _by_hand()
    for m in METHODS:
        assert _name_of(parse_method(m)) == m
    assert parse_method("dexs-pn2-cr-dpmk").family == "dexs-pn2" and method_family("ffhnet-cr").name == "ffhnet"
    assert suggest_method("dexs-bps-esr2-pg") == "dexs-bps-pg-esr2"
    assert suggest_method("dexs-bps-dpm-cr-egd") == "dexs-bps-egd-cr-dpm"
    assert suggest_method("ffhnet-cr-esr2") == "ffhnet-esr2-cr"
    for none in ("dexs-bps-pg-esr2", "ffhnet-egd", "dexs-bps-esr2-esr2", "dexs-bps-foo", "nope", "dexs-bps-"):
        assert suggest_method(none) is None
    with pytest.raises(ValueError, match="unknown method 'dexs-bps-esr2-pg' \\(did you mean 'dexs-bps-pg-esr2'\\?"):
        parse_method("dexs-bps-esr2-pg")
    for bad in ("ffhnet-egd", "unidexgrasp-cr", "ffhnet-dpm", "dexs-bps-esr2-egd", "dexs-bps-pg-egd", "ffhnet-pg",
                "unidexgrasp-pg", "dexs", ""):
        with pytest.raises(ValueError, match="unknown method"):
            parse_method(bad)


def test_every_family_names_registered_model_kinds_and_the_benches_read_their_lists_from_it():
    from dexgrasp_system.bench import grasps, station

    for f in FAMILIES.values():
        assert f.generator in KINDS and (f.own_evaluator is None or KINDS[f.own_evaluator].is_classifier)
        assert (f.sample is None) == f.complete_cloud  # only UniDexGrasp plans in a pipeline of its own
    for bench in ("grasps", "station"):
        names = bench_methods(bench)
        assert len(names) == len(set(names)) and all(parse_method(m) for m in names)
    assert grasps.DEFAULT_METHODS == bench_methods("grasps")
    assert station.METHODS == ("oracle", "oracle-sustained", *bench_methods("station"))  # the execution ceiling first


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_model_kind_is_trainable_loadable_and_plannable(kind, tmp_path):
    import dexgrasp_system.train.__main__ as cli
    from dexgrasp_system.models.checkpoint import load_checkpoint, save_checkpoint
    from dexgrasp_system.planning.planner import CHECKPOINTS
    from dexgrasp_system.train.config import TrainConfig

    k = model_kind(kind)
    assert cli.parse_args(["--model", kind]).model == kind and cli.recipe(kind)["steps"] > 0
    assert TrainConfig(model=kind).name == k.checkpoint == CHECKPOINT_NAMES[kind] == CHECKPOINTS[k.planner_arg]
    model = k.build(RunSize(num_bps=32))
    assert type(model) is k.model_cls and MODEL_FAMILIES[k.family] == (k.model_cls, k.config_cls)
    if k.condition == "bps":
        assert model.config.num_bps == 32
    save_checkpoint(tmp_path / k.checkpoint, model)
    assert type(load_checkpoint(tmp_path / k.checkpoint, family=k.family).model) is k.model_cls


def test_kinds_refuse_configs_that_are_not_theirs():
    assert len(set(CHECKPOINT_NAMES.values())) == len(KINDS)
    with pytest.raises(ValueError, match="needs a DexSamplerConfig with encoder='pn2'"):
        model_kind("sampler-pn2").build(config=DexSamplerConfig())
    with pytest.raises(ValueError, match="needs a DexEvaluatorConfig"):
        model_kind("evaluator").build(config=DexSamplerConfig())
    with pytest.raises(ValueError, match="unknown model kind 'sampler2'.*sampler-pn2"):
        model_kind("sampler2")


def test_the_planner_takes_its_models_by_the_registered_keys_only():
    from dexgrasp_system.planning.planner import GraspPlanner

    bps, norm = BpsBasis.make(32, 0.2, 0), GraspNormalizer(np.full(16, -0.5), np.full(16, 1.5))
    ev = DexEvaluator(DexEvaluatorConfig(width=16, num_bps=32))
    assert set(GraspPlanner(evaluator=ev, bps=bps, normalizer=norm).models) == {k.planner_arg for k in KINDS.values()}
    with pytest.raises(TypeError, match="unknown model.*'samplr'.*known: sampler"):
        GraspPlanner(samplr=ev, bps=bps, normalizer=norm)
    with pytest.raises(ValueError, match="sampler must be a DexSampler, got DexEvaluator"):
        GraspPlanner(sampler=ev, bps=bps, normalizer=norm)
    assert dataclasses.is_dataclass(parse_method("dexs-bps"))
