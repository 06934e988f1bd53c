"""GraspPlanner end-to-end on tiny random models: every method, determinism, input validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.models.ffhnet import FFHNet, FFHNetConfig, FFHNetEvaluator, FFHNetEvaluatorConfig
from dexgrasp_system.models.pointnet2 import PointNet2Config
from dexgrasp_system.planning.planner import METHODS, GraspPlanner, PlannerConfig, parse_method

torch.set_num_threads(1)
K = 64  # tiny BPS
DESIGN_METHODS = ("ffhnet", "ffhnet-esr1", "ffhnet-esr2", "dexs-pn2", "dexs-bps", "dexs-bps-esr1", "dexs-bps-esr2",
                  "dexs-bps-egd", "dexs-bps-egd-esr1", "dexs-bps-egd-esr2")
CONFIG = PlannerConfig(diffusion=DiffusionConfig(num_train_timesteps=6, ddim_steps=3), esr_steps=3,
                       esr_delta=0.01, egd_lambda=1.0)


def _tiny_sampler(encoder: str) -> DexSampler:
    pn2 = PointNet2Config(num_centroids=(16, 8), group_size=(8, 8), mlp1=(8,), mlp2=(8,), mlp_global=(16,),
                          radii=(0.05, 0.1))
    return DexSampler(DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8, ff_mult=1, num_bps=K,
                                       num_context_tokens=4, encoder=encoder, pn2=pn2))


def _normalizer() -> GraspNormalizer:
    return GraspNormalizer(np.full(16, -0.5), np.full(16, 1.5))


@pytest.fixture(scope="module")
def planner(tiny_unidex_config) -> GraspPlanner:
    from dexgrasp_system.models.unidexgrasp import UniDexGrasp

    torch.manual_seed(0)
    return GraspPlanner(unidexgrasp=UniDexGrasp(tiny_unidex_config),
        sampler=_tiny_sampler("bps"), pn2_sampler=_tiny_sampler("pn2"),
        evaluator=DexEvaluator(DexEvaluatorConfig(width=16, num_blocks=1, num_bps=K)),
        ffhnet=FFHNet(FFHNetConfig(width=16, num_blocks=1, num_bps=K)),
        ffhnet_evaluator=FFHNetEvaluator(FFHNetEvaluatorConfig(width=16, num_blocks=1, num_bps=K)),
        bps=BpsBasis.make(K, 0.2, 0), normalizer=_normalizer(), config=CONFIG)


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    d = rng.standard_normal((128, 3))
    return 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True)  # a 5 cm sphere in O


def test_method_names_parse():
    assert set(DESIGN_METHODS) <= set(METHODS)
    for sfx in ("-ddim", "-dpm", "-unipc"):  # the -pg forms (beyond DESIGN): tests/test_registry.py
        assert {m for m in METHODS if m.endswith(sfx) and "-pg" not in m} == {
            f"{m}{cr}{sfx}" for m in DESIGN_METHODS for cr in ("", "-cr") if m.startswith("dexs")}
    assert {"dexs-bps-cr", "dexs-bps-esr2-cr", "dexs-bps-egd-esr2-cr", "ffhnet-cr"} <= set(METHODS)
    s = parse_method("dexs-bps-egd-esr2-cr-dpm")
    assert (s.family, s.egd, s.refinement, s.cloud_refine, s.scheduler) == ("dexs-bps", True, "esr2", True, "dpm")
    assert parse_method("dexs-bps-esr2-unipc").scheduler == "unipc" and parse_method("dexs-bps").scheduler == "ddpm"
    s = parse_method("dexs-bps-egd-esr2-ddim")
    assert (s.family, s.egd, s.refinement, s.scheduler) == ("dexs-bps", True, "esr2", "ddim")
    s = parse_method("ffhnet-esr2")
    assert (s.family, s.egd, s.refinement, s.scheduler) == ("ffhnet", False, "esr2", "ddpm")
    assert parse_method("dexs-pn2").family == "dexs-pn2"
    with pytest.raises(ValueError, match="known methods: ffhnet"):
        parse_method("dexs-bps-esr3")


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs(planner, cloud, method):
    r = planner.plan(cloud, num_grasps=6, method=method, seed=1)
    assert r.grasps_O.shape == (6, 25) and r.scores.shape == (6,)
    assert np.isfinite(r.grasps_O).all() and np.isfinite(r.scores).all()
    assert np.all(np.diff(r.scores) <= 0) and ((r.scores >= 0) & (r.scores <= 1)).all()
    R = torch.as_tensor(r.grasps_O[:, 3:9])
    assert torch.allclose(torch.cat([rot6d_to_matrix(R)[..., 0], rot6d_to_matrix(R)[..., 1]], -1), R, atol=1e-6)
    assert r.method == method and r.seed == 1
    assert set(r.timings_ms) == {"encode", "sample", "refine", "evaluate", "cloud_refine", "total"}
    assert all(v >= 0 for v in r.timings_ms.values())
    assert r.timings_ms["total"] >= r.timings_ms["sample"]


def test_cr_refines_the_best_k_rescores_them_and_leaves_the_rest(planner, cloud):
    import dataclasses

    p = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                     config=dataclasses.replace(planner.config, cr_top_k=3))
    base = p.plan(cloud, 7, "dexs-bps-esr2", seed=5)
    cr = p.plan(cloud, 7, "dexs-bps-esr2-cr", seed=5)
    assert parse_method("dexs-bps-esr2-cr").cloud_refine and not parse_method("dexs-bps-esr2").cloud_refine
    np.testing.assert_allclose(cr.grasps_O[3:], base.grasps_O[3:])  # below the top 3: untouched, same order
    np.testing.assert_allclose(cr.scores[3:], base.scores[3:])
    assert not np.allclose(cr.grasps_O[:3], base.grasps_O[:3])
    x = p.normalizer.normalize(torch.as_tensor(cr.grasps_O[:3])).float()  # the refined ones carry their own scores
    np.testing.assert_allclose(p.models["evaluator"].predict_proba(x, p.bps.encode(cloud)).numpy(), cr.scores[:3],
                               atol=1e-5)
    assert np.all(np.diff(cr.scores[:3]) <= 0) and cr.timings_ms["cloud_refine"] > 0
    plane = p.plan(cloud, 7, "dexs-bps-esr2-cr", seed=5, support_plane_O=[0.0, 0.0, 1.0, 0.5])
    assert not np.allclose(plane.grasps_O[:3], cr.grasps_O[:3])  # the table term acts


def test_ranking_scores_are_the_evaluators(planner, cloud):
    r = planner.plan(cloud, num_grasps=5, method="dexs-bps", seed=0)
    x = planner.normalizer.normalize(torch.as_tensor(r.grasps_O)).float()
    bps = planner.bps.encode(cloud).expand(5, -1)
    assert np.allclose(planner.models["evaluator"].predict_proba(x, bps).numpy(), r.scores, atol=1e-5)


def test_egd_and_esr_change_the_result(planner, cloud):
    base = planner.plan(cloud, 4, "dexs-bps", seed=2).grasps_O
    assert not np.allclose(planner.plan(cloud, 4, "dexs-bps-egd", seed=2).grasps_O, base)
    assert not np.allclose(planner.plan(cloud, 4, "dexs-bps-esr2", seed=2).grasps_O, base)


def test_deterministic_for_a_seed(planner, cloud):
    a = planner.plan(cloud, 4, "dexs-bps-egd-esr2", seed=3)
    b = planner.plan(cloud, 4, "dexs-bps-egd-esr2", seed=3)
    c = planner.plan(cloud, 4, "dexs-bps-egd-esr2", seed=4)
    assert np.array_equal(a.grasps_O, b.grasps_O) and np.array_equal(a.scores, b.scores)
    assert not np.allclose(a.grasps_O, c.grasps_O)
    assert np.array_equal(planner.plan(torch.as_tensor(cloud), 4, "ffhnet", 3).grasps_O,
                          planner.plan(cloud, 4, "ffhnet", 3).grasps_O)


@pytest.mark.parametrize("bad, match", [
    ("nan", "NaN"), ("few", "at least 64"), ("far", "segment the object and centre"),
    ("shape", "shape"), ("batch", r"\(N, 3\)"), ("int", "float"), ("list", "numpy array or torch tensor")])
def test_bad_clouds_raise(planner, cloud, bad, match):
    p = {"nan": np.where(np.arange(128)[:, None] == 5, np.nan, cloud), "few": cloud[:10], "far": cloud + 1.0,
         "shape": cloud[:, :2], "batch": cloud[None], "int": (cloud * 1000).astype(np.int64),
         "list": cloud.tolist()}[bad]
    with pytest.raises(ValueError, match=match):
        planner.plan(p, 4, "dexs-bps")


@pytest.mark.parametrize("bad, match", [
    ("one_point", "distinct points"), ("origin", "distinct points"),
    ("off_centre", r"lies 0\.2\d\d m outside the cloud's bounding box \(its centroid is 0\.300 m"),
    ("line", "a point or a line")])
def test_clouds_no_planner_can_understand_are_refused_before_scoring(planner, cloud, bad, match):
    """The confidently-wrong cases of the robustness issue: 2048 copies of one point, every point at the
    origin, a cloud 0.3 m off O's origin (inside the 0.4 m reach check), a line."""
    t = np.linspace(-0.05, 0.05, 2048)
    p = {"one_point": np.tile([[0.01, -0.02, 0.005]], (2048, 1)), "origin": np.zeros((2048, 3)),
         "off_centre": cloud - cloud.mean(axis=0) + [0.3, 0.0, 0.0],
         "line": np.stack([t, 0.001 * t, np.zeros_like(t)], axis=1)}[bad]
    for method in ("dexs-bps", "ffhnet"):
        with pytest.raises(ValueError, match=match):
            planner.plan(p, 4, method)


@pytest.mark.parametrize("seed", [-1, 2**70, 1.5, True])
def test_bad_seeds_are_named(planner, cloud, seed):
    with pytest.raises(ValueError, match="seed"):
        planner.plan(cloud, 4, "dexs-bps", seed=seed)


def test_bad_method_and_missing_models(planner, cloud):
    with pytest.raises(ValueError, match="unknown method 'ffhnet-ddim'.*dexs-bps-egd-esr2"):
        planner.plan(cloud, 4, "ffhnet-ddim")
    with pytest.raises(ValueError, match="num_grasps"):
        planner.plan(cloud, 0, "dexs-bps")
    only_ffh = GraspPlanner(ffhnet=planner.models["ffhnet"], ffhnet_evaluator=planner.models["ffhnet_evaluator"],
                            bps=planner.bps, normalizer=planner.normalizer, config=CONFIG)
    assert only_ffh.available_methods() == ("ffhnet", "ffhnet-esr1", "ffhnet-esr2", "ffhnet-cr", "ffhnet-esr1-cr",
                                            "ffhnet-esr2-cr")
    assert only_ffh.plan(cloud, 3, "ffhnet-esr2").grasps_O.shape == (3, 25)  # FFHNet evaluator fallback
    for m in ("dexs-bps", "dexs-pn2", "dexs-bps-egd-ddim"):
        with pytest.raises(ValueError, match=f"method '{m}' needs the"):
            only_ffh.plan(cloud, 3, m)
    with pytest.raises(ValueError, match="expects 64 BPS features"):
        GraspPlanner(sampler=planner.models["sampler"], bps=BpsBasis.make(32, 0.2, 0),
                     normalizer=planner.normalizer)


def test_from_pretrained_on_empty_dir(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"dexs_bps\.safetensors.*make train"):
        GraspPlanner.from_pretrained(tmp_path)


def test_from_pretrained_round_trip(planner, cloud, tmp_path):
    from dexgrasp_system.models.checkpoint import save_checkpoint

    for key, name in (("sampler", "dexs_bps"), ("evaluator", "dexevaluator")):
        save_checkpoint(tmp_path / name, planner.models[key], planner.normalizer, planner.bps)
    loaded = GraspPlanner.from_pretrained(tmp_path, config=CONFIG)
    assert loaded.available_methods() == tuple(m for m in METHODS if m.startswith("dexs-bps"))
    a, b = loaded.plan(cloud, 3, "dexs-bps-esr1", 5), planner.plan(cloud, 3, "dexs-bps-esr1", 5)
    assert np.allclose(a.grasps_O, b.grasps_O, atol=1e-6)


def test_the_planner_samples_under_the_schedule_its_sampler_was_trained_with(tmp_path):
    import dataclasses

    from dexgrasp_system.models.diffusion import DiffusionConfig
    from dexgrasp_system.planning.planner import PlannerConfig, _with_trained_schedule

    trained = dataclasses.asdict(DiffusionConfig(beta_end=0.02))
    got = _with_trained_schedule(None, trained, tmp_path / "dexs_bps")
    assert got.diffusion.beta_end == 0.02 and got.diffusion.ddim_steps == DiffusionConfig().ddim_steps
    # other settings of the caller's diffusion config (the DDIM step count) are kept
    kept = _with_trained_schedule(PlannerConfig(diffusion=DiffusionConfig(ddim_steps=5)), trained, tmp_path)
    assert kept.diffusion.ddim_steps == 5 and kept.diffusion.beta_end == 0.02
    # a checkpoint without the record (older weights) keeps the default
    assert _with_trained_schedule(None, None, tmp_path).diffusion == DiffusionConfig()
    with pytest.raises(ValueError, match="noise schedule"):
        _with_trained_schedule(PlannerConfig(diffusion=DiffusionConfig(beta_end=0.03)), trained, tmp_path)
    with pytest.raises(ValueError, match="unreadable noise schedule"):
        _with_trained_schedule(None, {"beta_end": 0.02, "warp": 1}, tmp_path)
    # a skip-trained sampler brings its target and data scale; one recorded before sigma_data takes the default
    skip = _with_trained_schedule(None, dataclasses.asdict(DiffusionConfig(prediction="skip_edm", sigma_data=0.4)),
                                  tmp_path)
    assert (skip.diffusion.prediction, skip.diffusion.sigma_data) == ("skip_edm", 0.4)
    older = {k: v for k, v in trained.items() if k != "sigma_data"}
    assert _with_trained_schedule(None, older, tmp_path).diffusion.sigma_data == DiffusionConfig().sigma_data


def test_a_broken_optional_checkpoint_disables_only_its_methods(tmp_path, cloud):
    import shutil

    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, BrokenCheckpointWarning

    for f in DEFAULT_WEIGHTS_DIR.iterdir():
        if f.suffix in (".json", ".safetensors"):
            shutil.copy(f, tmp_path / f.name)
    (tmp_path / "ffhnet.json").unlink()  # the user's accident from the robustness issue
    with pytest.warns(BrokenCheckpointWarning, match="ffhnet"):
        p = GraspPlanner.from_pretrained(tmp_path)
    assert "dexs-bps" in p.available_methods() and "ffhnet" not in p.available_methods()
    assert p.plan(cloud, 2, "dexs-bps").grasps_O.shape == (2, 25)
    with pytest.raises(ValueError, match="ffhnet"):
        p.plan(cloud, 2, "ffhnet")
    (tmp_path / "dexevaluator.json").unlink()  # a required one still stops the load, naming the file
    with pytest.raises(FileNotFoundError, match="dexevaluator.json"):
        GraspPlanner.from_pretrained(tmp_path)


def test_the_shared_planner_loads_once_and_again_when_a_checkpoint_changes(tmp_path):
    import os
    import shutil

    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR

    for f in DEFAULT_WEIGHTS_DIR.glob("dexs_bps.*"):
        shutil.copy(f, tmp_path / f.name)
    for f in DEFAULT_WEIGHTS_DIR.glob("dexevaluator.*"):
        shutil.copy(f, tmp_path / f.name)
    first = GraspPlanner.shared(tmp_path)
    assert GraspPlanner.shared(tmp_path) is first  # warm: not loaded again
    evaluator = tmp_path / "dexevaluator.json"
    os.utime(evaluator, ns=(evaluator.stat().st_atime_ns, evaluator.stat().st_mtime_ns + 10**9))
    again = GraspPlanner.shared(tmp_path)
    assert again is not first and GraspPlanner.shared(tmp_path) is again


def test_few_step_solvers_take_few_steps_by_default(planner, cloud, monkeypatch):
    import dataclasses

    import dexgrasp_system.planning.methods as methods_module
    import dexgrasp_system.planning.planner as planner_module

    seen = []
    real = methods_module.sample  # the diffusion families sample through planning/methods.py
    monkeypatch.setattr(methods_module, "sample", lambda *a, **k: seen.append((a[3], a[4])) or real(*a, **k))
    big = dataclasses.replace(CONFIG, diffusion=dataclasses.replace(CONFIG.diffusion, num_train_timesteps=50))
    p = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer, config=big)
    p.plan(cloud, 2, "dexs-bps-dpm", seed=0)
    p.plan(cloud, 2, "dexs-bps", seed=0)
    assert seen == [("dpm", planner_module.FEW_STEPS), ("ddpm", 50)]
    assert planner_module.FEW_STEPS == 5


def test_cr_passes_the_completers_hidden_surface_to_the_refinement(planner, cloud, monkeypatch):
    import dataclasses

    from dexgrasp_system.models.completion import ShapeCompleter, ShapeCompleterConfig
    from dexgrasp_system.planning.cloud_refine import CloudRefiner

    torch.manual_seed(1)
    completer = ShapeCompleter(ShapeCompleterConfig(num_bps=K, hidden=8, latent=8, decoder_hidden=8, num_points=12))
    models = {**planner.models, "completer": completer}
    seen = []
    real = CloudRefiner.refine

    def spy(self, grasps_O, p_OP, plane_O=None, hidden_O=None):
        seen.append(None if hidden_O is None else np.asarray(hidden_O).copy())
        return real(self, grasps_O, p_OP, plane_O, hidden_O)

    monkeypatch.setattr(CloudRefiner, "refine", spy)
    with_c = GraspPlanner(**models, bps=planner.bps, normalizer=planner.normalizer, config=CONFIG)
    off = GraspPlanner(**models, bps=planner.bps, normalizer=planner.normalizer,
                       config=dataclasses.replace(CONFIG, cr_completion=False))
    a, b = with_c.plan(cloud, 5, "dexs-bps-cr", seed=2), off.plan(cloud, 5, "dexs-bps-cr", seed=2)
    expected = completer(planner.bps.encode(cloud).float())[0].detach().numpy()
    np.testing.assert_allclose(seen[0], expected, atol=1e-6)  # the prediction from this cloud's BPS, in O
    assert seen[1] is None  # cr_completion off: the view alone
    assert not np.allclose(a.grasps_O, b.grasps_O)
    with pytest.raises(ValueError, match="completer expects 32 BPS features but the basis has 64"):
        GraspPlanner(completer=ShapeCompleter(ShapeCompleterConfig(num_bps=32)), sampler=planner.models["sampler"],
                     bps=planner.bps, normalizer=planner.normalizer)


def test_physics_guidance_steers_the_pg_methods_and_is_unguided_sampling_when_off(planner, cloud):
    import dataclasses

    def with_config(**kw):
        return GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                            config=dataclasses.replace(planner.config, **kw))

    base = planner.plan(cloud, 6, "dexs-bps", seed=3).grasps_O
    for off in ({"pg_t_max": 0}, {"pg_lambda": 0.0}):  # bit-identical to unguided
        np.testing.assert_array_equal(with_config(**off).plan(cloud, 6, "dexs-bps-pg", seed=3).grasps_O, base)
    guided = with_config(pg_t_max=100).plan(cloud, 6, "dexs-bps-pg", seed=3).grasps_O
    assert np.isfinite(guided).all() and not np.allclose(guided, base)
    np.testing.assert_array_equal(with_config(pg_t_max=100).plan(cloud, 6, "dexs-bps", seed=3).grasps_O, base)
    assert parse_method("dexs-bps-egd-pg-esr2-cr").physics and not parse_method("dexs-bps-egd-esr2-cr").physics
    with pytest.raises(ValueError, match="unknown method 'ffhnet-pg'"):
        planner.plan(cloud, 6, "ffhnet-pg")


def test_esr_top_k_refines_only_the_best_scored_rows():
    """GraspPlanner._esr against refine.esr2 run by hand on the rows a score ranks first."""
    from dexgrasp_system.planning.refine import esr2

    target = torch.linspace(-0.5, 0.5, 25)

    def score(x):
        return torch.exp(-((x - target) ** 2).sum(dim=1))

    x = target + torch.linspace(0.1, 1.0, 6)[:, None] * torch.ones(25)  # row 0 is the closest: best-scored
    x = x[torch.tensor([3, 0, 5, 1, 4, 2])]  # shuffled, so the top rows are not the first rows
    cfg = dict(esr_steps=4, esr_delta=0.05)
    top2 = GraspPlanner.__new__(GraspPlanner)
    top2.config = PlannerConfig(esr_top_k=2, **cfg)
    out = top2._esr(esr2, score, score, x, torch.Generator().manual_seed(7))
    rows = torch.tensor([1, 3])  # the two closest to target
    ref = esr2(score, x[rows], 4, 0.05, torch.Generator().manual_seed(7)).x_best
    assert torch.equal(out[rows], ref) and not torch.equal(ref, x[rows])
    others = torch.tensor([0, 2, 4, 5])
    assert torch.equal(out[others], x[others])
    for k in (None, 6, 50):  # every row: ESR as the paper runs it
        allk = GraspPlanner.__new__(GraspPlanner)
        allk.config = PlannerConfig(esr_top_k=k, **cfg)
        assert torch.equal(allk._esr(esr2, score, score, x, torch.Generator().manual_seed(7)),
                           esr2(score, x, 4, 0.05, torch.Generator().manual_seed(7)).x_best)


def test_esr_depth_target_is_the_score_times_the_depth_likelihood_and_climbs_out(planner, cloud):
    """ESR's target with esr_depth_scale_m: D(x) exp(-depth / scale), depth the deepest cloud point inside the hand by
    the dense hand SDF (an independent computation); ESR on it moves a hand whose palm sits in a 5 cm sphere's cloud
    (1.1 cm deep; 2 cm along -x of H clears it) to a shallower state, where D alone (constant here) gives the chain
    nothing to climb."""
    import dataclasses

    from dexgrasp_system.planning.refine import esr2

    scale = 0.005
    p = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                     config=dataclasses.replace(CONFIG, esr_depth_scale_m=scale))

    def score(xx):
        return torch.full((len(xx),), 0.5, dtype=xx.dtype)

    target = p._esr_target(score, torch.as_tensor(cloud), None)
    g = torch.zeros(2, 25, dtype=torch.float64)
    g[:, 3], g[:, 7] = 1.0, 1.0  # R = I
    g[:, 9:] = 0.3
    g[:, :3] = torch.tensor([[-0.05, 0.0, -0.05], [0.0, 0.0, -0.4]])  # the palm's side in the sphere; well clear
    x = p.normalizer.normalize(g).float()
    cr = p._cloud_refiner()
    pts = torch.as_tensor(cloud, dtype=torch.float64)
    q = p.normalizer.denormalize(x.double())[:, 9:]
    t = p.normalizer.denormalize(x.double())[:, :3]
    dense = torch.relu(-cr.hand_sdf(q, (pts[None] - t[:, None]))).amax(1)  # R = I: p_HQ = p_OQ - t
    assert dense[0] > 0.01 and dense[1] == 0  # the cases are what they claim
    np.testing.assert_allclose(target(x).numpy(), (0.5 * torch.exp(-dense / scale)).numpy(), rtol=1e-5)
    best = esr2(target, x[:1], 40, 0.05, torch.Generator().manual_seed(0)).x_best
    assert cr.deepest(p.normalizer.denormalize(best.double()), pts) < 0.5 * dense[0]
    flat = esr2(score, x[:1], 40, 0.05, torch.Generator().manual_seed(0))  # D alone: every state scores alike
    assert torch.equal(flat.x_best, x[:1])
    with pytest.raises(ValueError, match="esr_depth_scale_m"):
        PlannerConfig(esr_depth_scale_m=-0.001)


def test_esr_uses_the_depth_target_only_when_asked(planner, cloud, monkeypatch):
    """esr_depth_scale_m 0: the chains climb D alone (the target is never built); > 0: the ESR methods build it,
    and the methods without ESR are unchanged to the bit."""
    import dataclasses

    built = []
    real = GraspPlanner._esr_target

    def spy(self, *a):
        built.append(1)
        return real(self, *a)

    monkeypatch.setattr(GraspPlanner, "_esr_target", spy)
    off = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                       config=dataclasses.replace(CONFIG, esr_depth_scale_m=0.0))
    on = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                      config=dataclasses.replace(CONFIG, esr_depth_scale_m=0.005, esr_delta=0.05))
    off.plan(cloud, 5, "dexs-bps-esr2", seed=1)
    assert not built
    np.testing.assert_array_equal(on.plan(cloud, 5, "dexs-bps", seed=1).grasps_O,
                                  off.plan(cloud, 5, "dexs-bps", seed=1).grasps_O)
    assert not built
    on.plan(cloud, 5, "dexs-bps-esr2", seed=1)
    assert built


def test_esr_top_k_in_a_plan(planner, cloud):
    """With esr_top_k=1, one grasp of the unrefined plan moves and the others are the same grasps."""
    import dataclasses

    base = planner.plan(cloud, 6, "dexs-bps", seed=4).grasps_O

    def unmoved(top_k):
        cfg = dataclasses.replace(CONFIG, esr_top_k=top_k, esr_steps=30, esr_delta=0.05)
        p = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer, config=cfg)
        return sum(any(np.array_equal(g, b) for b in base) for g in p.plan(cloud, 6, "dexs-bps-esr2", seed=4).grasps_O)

    assert unmoved(1) == 5
    assert unmoved(None) < 5  # every chain refines: more than one grasp moves
    with pytest.raises(ValueError, match="esr_top_k"):
        PlannerConfig(esr_top_k=0)


def test_warm_up_runs_once_and_leaves_plans_unchanged(planner, cloud):
    import dataclasses

    fresh = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                         config=dataclasses.replace(CONFIG))
    before = fresh.plan(cloud, 5, "dexs-bps-esr2-dpm", seed=1)
    warmed = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                          config=dataclasses.replace(CONFIG))
    ms = warmed.warm_up("dexs-bps-esr2-dpm")
    assert ms is not None and ms > 0
    assert warmed.warm_up("dexs-bps-esr2-dpm") is None  # already warm
    after = warmed.plan(cloud, 5, "dexs-bps-esr2-dpm", seed=1)
    assert np.array_equal(before.grasps_O, after.grasps_O) and np.array_equal(before.scores, after.scores)
    assert warmed.warm_up("dexs-bps-cr") is not None  # each method is warmed on its own
    with pytest.raises(ValueError, match="unknown method"):
        warmed.warm_up("dexs-bps-esr3")


def test_a_pool_returns_the_evaluators_best_of_pool_times_as_many_samples(planner, cloud):
    """pool=3 with 4 grasps is the best 4 of the 12-grasp plan with the same seed (the same 12 samples), in
    its order; ranked before -cr, so CR refines those 4."""
    import dataclasses

    def pooled(pool):
        return GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                            config=dataclasses.replace(CONFIG, pool=pool))

    whole = planner.plan(cloud, 12, "dexs-bps", seed=6)
    best = pooled(3).plan(cloud, 4, "dexs-bps", seed=6)
    assert best.grasps_O.shape == (4, 25)
    np.testing.assert_array_equal(best.grasps_O, whole.grasps_O[:4])
    np.testing.assert_array_equal(best.scores, whole.scores[:4])
    assert best.scores.min() >= np.median(whole.scores)  # the best third of the pool
    cr_pool = pooled(3).plan(cloud, 4, "dexs-bps-cr", seed=6)  # CR on all 4 (cr_top_k 32)
    cr_top4 = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                           config=dataclasses.replace(CONFIG, cr_top_k=4)).plan(cloud, 12, "dexs-bps-cr", seed=6)
    np.testing.assert_allclose(cr_pool.grasps_O, cr_top4.grasps_O[:4], atol=1e-9)  # CR on the same best 4
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="pool"):
            PlannerConfig(pool=bad)
    with pytest.raises(ValueError, match="pool=2 needs an evaluator"):
        pooled(2).plan(cloud, 4, "unidexgrasp", seed=0)


def test_the_sampling_temperatures_reach_the_sampler_and_are_checked(planner, cloud, monkeypatch):
    import dataclasses

    import dexgrasp_system.planning.methods as methods_module

    seen = []
    real = methods_module.sample
    monkeypatch.setattr(methods_module, "sample", lambda *a, **k: seen.append(
        (k["step_noise_scale"], k["init_noise_scale"])) or real(*a, **k))
    cooled = GraspPlanner(**planner.models, bps=planner.bps, normalizer=planner.normalizer,
                          config=dataclasses.replace(CONFIG, step_noise_scale=0.5, init_noise_scale=0.8))
    cold = cooled.plan(cloud, 3, "dexs-bps-ddpms", seed=2)
    assert seen == [(0.5, 0.8)]
    default = planner.plan(cloud, 3, "dexs-bps-ddpms", seed=2)
    assert not np.allclose(cold.grasps_O, default.grasps_O)
    assert seen[-1] == (0.0, 1.0)  # the default on the strided steps: posterior means, no fresh noise
    np.testing.assert_array_equal(default.grasps_O, planner.with_config(step_noise_scale=0.0).plan(
        cloud, 3, "dexs-bps-ddpms", seed=2).grasps_O)
    planner.plan(cloud, 3, "dexs-bps", seed=2)
    assert seen[-1] == (1.0, 1.0)  # DDPM-100 keeps the paper's sampler
    assert planner.config.step_noise_scale is None and PlannerConfig(step_noise_scale=None).step_noise_scale is None
    with pytest.raises(ValueError, match="ancestral"):
        cooled.plan(cloud, 3, "dexs-bps-dpm", seed=2)
    for key in ("step_noise_scale", "init_noise_scale", "guidance_scale"):
        for bad in (-1.0, float("nan")):
            with pytest.raises(ValueError, match=key):
                PlannerConfig(**{key: bad})
    with pytest.raises(ValueError, match="init_noise_scale"):
        PlannerConfig(init_noise_scale=None)


def test_guidance_scale_reaches_the_sampler_and_needs_a_null_condition(planner, cloud, monkeypatch):
    import dexgrasp_system.planning.methods as methods_module
    from dexgrasp_system.planning.methods import parse_method_variant

    seen = []
    real = methods_module.sample
    monkeypatch.setattr(methods_module, "sample", lambda *a, **k: seen.append(k["guidance_scale"]) or real(*a, **k))
    planner.plan(cloud, 3, "dexs-bps-ddpms", seed=2)
    assert seen == [1.0]  # unguided unless asked
    assert parse_method_variant("dexs-bps-ddpms@guidance_scale=2.5") == ("dexs-bps-ddpms", {"guidance_scale": 2.5})
    with pytest.raises(ValueError, match="cond-drop"):  # this sampler learned no null condition
        planner.with_config(guidance_scale=2.0).plan(cloud, 3, "dexs-bps-ddpms", seed=2)
    assert seen[-1] == 2.0


def test_a_sampler_with_a_null_condition_plans_at_the_schedulers_default_guidance(planner, cloud, monkeypatch):
    import dexgrasp_system.planning.methods as methods_module

    seen = []
    real = methods_module.sample
    monkeypatch.setattr(methods_module, "sample", lambda *a, **k: seen.append(k["guidance_scale"]) or real(*a, **k))
    monkeypatch.setattr(methods_module, "GUIDANCE", {"ddpms": 1.7})
    torch.manual_seed(3)
    null_sampler = DexSampler(dataclasses.replace(planner.models["sampler"].config, cond_drop=0.2)).eval()
    guided = GraspPlanner(bps=planner.bps, normalizer=planner.normalizer, config=planner.config,
                          **{**planner.models, "sampler": null_sampler})
    planner.plan(cloud, 3, "dexs-bps-ddpms", seed=2)  # no null condition: never guided by default
    guided.plan(cloud, 3, "dexs-bps-ddpms", seed=2)
    guided.plan(cloud, 3, "dexs-bps", seed=2)  # the paper's DDPM-100: not in GUIDANCE, unguided
    guided.with_config(guidance_scale=1.0).plan(cloud, 3, "dexs-bps-ddpms", seed=2)  # asked for: as asked
    assert seen == [1.0, 1.7, 1.0, 1.0]
    a = guided.plan(cloud, 3, "dexs-bps-ddpms", seed=2).grasps_O
    np.testing.assert_array_equal(a, guided.with_config(guidance_scale=1.7).plan(cloud, 3, "dexs-bps-ddpms",
                                                                                seed=2).grasps_O)
    assert not np.allclose(a, guided.with_config(guidance_scale=1.0).plan(cloud, 3, "dexs-bps-ddpms",
                                                                          seed=2).grasps_O)


def test_with_config_shares_the_models_and_changes_only_the_config(planner):
    assert planner.with_config() is planner
    cooled = planner.with_config(step_noise_scale=0.0, pool=2)
    assert cooled.models["sampler"] is planner.models["sampler"] and cooled.bps is planner.bps
    assert (cooled.config.step_noise_scale, cooled.config.pool) == (0.0, 2)
    assert cooled.config.diffusion == planner.config.diffusion and planner.config.pool == 1
    with pytest.raises(ValueError, match="step_noise_scale"):
        planner.with_config(step_noise_scale=-1.0)
