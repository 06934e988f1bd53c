# Per-model training length and learning rate for `make train` (python -m dexgrasp_system.train);
# --steps / --lr on the command line override them for every model of the run.
# Sized for this project's 2-core CPU machine (one process, one torch thread); `make train` of all seven models
# takes several hours there (the sampler's two stages about 69 min). Measured, on the committed dataset:
# - sampler: lr 1e-3 reached train/val eps-loss 0.507/0.538 at 1500 steps; lr 1e-4 0.547/0.553 at 2000.
# - sampler-pn2: ~0.3 s per step (4 clouds per batch through PointNet++, ~0.5 s beside other jobs), so fewer steps.
# - evaluators overfit the small dataset (val loss rising after ~1000 steps at lr 1e-4).
# - evaluator: on the whole dataset plus the sampler's own labelled grasps (data.sampled), class-balanced BCE
#   scores the test objects' sampled grasps with AUROC 0.69 and ECE 0.07 (unbalanced: 0.70, ECE 0.17) at 3000
#   steps (less than one epoch). With the shipped default sampler's own grasps relabelled (data.sampled
#   --method dexs-bps-ddpms), 20000 steps: AUROC 0.86 on those of the test objects; each sampled grasp listed 8
#   times in the table (sampled_repeat): 0.896, within one view 0.81, top-1 holds 73.9 % (random 36.7 %),
#   ECE 0.14 (bench evaluator; 25 min on one core beside two jobs).
#   The shipped evaluator learned the guided sampler's grasps (data.sampled relabelled with it; 46 % hold): on
#   those of the test objects AUROC 0.874, within one view 0.77, top-1 72.2 % (random 45.7 %), ECE 0.15, against
#   0.836 / 0.69 / 67.2 % for the evaluator of the FiLM sampler's grasps (15 min on one core beside another job).
#   Retrained on the relaxed sampler's grasps (53.6 % hold; 2026-12-25): 0.863 / 0.75 / 76.5 % against the shipped
#   one's 0.847 / 0.72 / 71.6 % on those; not shipped: make run's method held 66 of 90 station trials (69).
# - sampler at lr 1e-3 overfits too: val eps-loss 0.529 at 1500 steps, 0.543 at 2000, 0.587 at 8000.
# - sampler fit (bench fidelity, tools/fidelity_probes): dropout 0 and a cosine-decayed lr fit the training
#   objects far better than dropout 0.1 at a constant lr (4 objects, 3000 steps: strict 41 % vs 28 % of
#   the samples), and predicting x0 instead of eps fits better again (57 % vs 41 % on bottle and sphere);
#   30000 steps on the whole train set took 53 min on one core (beside other jobs).
# - FiLM (the BPS through an MLP, as a scale and shift in every residual block, beside the cross-attention
#   tokens) fits the 4 probe objects far better (73 % vs 60 %, tools/fidelity_probes/fit_probe.py --film) and,
#   on the whole split at 20000 steps (71 min on one core), +5.4 points strict on unseen objects (bench grasps).
#   On 4 and 16 objects the fit is bound by epochs per item (bench_results/fidelity_probes.md, item 9), but on
#   the whole split 128 more epochs did not move it (item 10: fidelity 25.9 vs 25.3 %, unseen 24.2 vs 26.1 %).
# - views_per_batch 32: a batch of 256 grasps draws 8 from each of 32 views, so the condition (BPS tokens, FiLM
#   MLP, cross-attention keys) is encoded 32 times a step, not 256; with fused Adam, a step on one core takes
#   ~0.09 s instead of 0.196 s, i.e. about twice the epochs per hour.
# - cond_drop 0.15: each view's BPS is replaced by a learned null condition with probability 0.15, so that planning
#   can use classifier-free guidance (PlannerConfig.guidance_scale). This recipe from scratch (30000 steps, 41 min)
#   held 46.6 % on bench fidelity at w 1.5 (FiLM sampler without the null: 40.6 %) and 37.9 % strict on all test +
#   egad_like objects (37.0 %). The FiLM sampler of the recipe before the 32-view batches (20000 steps, grasps
#   drawn uniformly), fine-tuned 4000 steps with --cond-drop 0.15 --lr 3e-4 in 32-view batches, held more (50.3 %,
#   41.2 %; README "Classifier-free guidance"), and ships; so that is the recipe: two stages, the first to
#   --runs/base/, the fine-tune (`finetune`, the first stage's entry with these keys replaced) from its weights.
#   Made again with it on the dataset 437f73e0 (2026-12-24; 62 + 6.6 min on one core beside a bench): 41.3 % strict
#   on all test + egad_like objects against the shipped sampler's 41.2 % (paired by object -14 of 6760 grasps,
#   standard error 50), bench fidelity 46.6 % / 0.52 cm against 50.3 % / 0.58 (-12 of 320, standard error 14).
# - the fine-tune learns the relaxed positives (data.relax: each strict positive with its flexion joints opened
#   until it starts within 1 mm of the surface, kept where strict still holds it), drawn uniformly (no 32-view
#   batches). From the same base (39494b9f), 4000 steps (16 min on one core): bench fidelity 61.6 % / 0.38 cm
#   against 50.3 % / 0.58 (+36 of 320, standard error 5.5), 52.1 % strict on all test + egad_like objects against
#   41.2 % (+662 of 6760, standard error 54), station (dexs-bps-esr2-ddpms, 2 seeds) 69 of 90 against 71
#   (dexs-bps-esr2-cr-ddpms: 68 against 73); it ships since 2026-12-25 (README Training, bench fidelity). Both
#   stages on relaxed positives did worse (bench fidelity 53.4 %, -26 of 320, standard error 9), and 8000 fine-tune
#   steps were level (60.6 %, -3 of 320, standard error 8). This fine-tune from make train's first stage on
#   today's data (37b839a; --resume skips the finished stage, 16 min): bench fidelity 55.3 % / 0.31 cm (-20 of
#   320, standard error 12), 55.2 % strict on 48 unseen objects against 57.3 % (-41 of 1920, standard error 23).
sampler: {steps: 20000, lr: 1.0e-3, lr_schedule: cosine, dropout: 0.0, prediction: sample, film: true,
          views_per_batch: null,
          finetune: {steps: 4000, lr: 3.0e-4, cond_drop: 0.15, views_per_batch: null, generator_sources: [relaxed]}}
# - sampler-pn2: the same diffusion recipe as DexS-BPS (x0 prediction, cosine lr, dropout 0, FiLM from the mean of
#   the PointNet++ tokens), so that Table II compares the encoders, not two recipes; 4 clouds per batch. On the
#   whole split: 47 min on one core beside three jobs, x0 L1 train/val 0.158/0.162, 16.2 % strict on unseen objects.
sampler-pn2: {steps: 4000, lr: 1.0e-3, lr_schedule: cosine, dropout: 0.0, prediction: sample, film: true}
evaluator: {steps: 20000, lr: 1.0e-4, class_balance: true, sampled_repeat: 8}
ffhnet: {steps: 6000, lr: 1.0e-4}
ffhnet-evaluator: {steps: 3000, lr: 1.0e-4}
# unidexgrasp: IPDF + flow + ContactNet on complete clouds, batches of 8 views x 16 grasps; ~0.55 s per step
# on one core (batch 128), so 4000 steps is about 40 min.
unidexgrasp: {steps: 4000, lr: 1.0e-3, lr_schedule: cosine, batch_size: 128}
# completion: the ShapeCompleter (models/completion.py) on views (BPS -> the complete cloud, Chamfer); items are
# views, batch_size of them per step.
completion: {steps: 8000, lr: 1.0e-3, lr_schedule: cosine, batch_size: 32}
