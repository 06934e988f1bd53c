"""Learned models: DexSampler (+ PointNet++ encoder), DexEvaluator, FFHNet, the BPS encoder, diffusion, checkpoints."""
