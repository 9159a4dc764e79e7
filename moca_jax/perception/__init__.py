"""moca_jax.perception: the frozen visual encoder and the instance segmenter.

  resnet     ResNet-18 in Flax (torchvision layout and names), ImageNet normalisation
  convert    encoder weight files: the project's .npz, torchvision state dicts (.npz / .pt)
  encoder    FrozenEncoder / load_encoder: uint8 frames -> (N, h, w, 512) features
  frames     frames with ground-truth instances (simulator replay; synthetic for tests)
  weights    where the weights are (configured, or the cached defaults) and which encoder a
             trained run used (its encoder.json): looked up, never made
  pretrain   default weights from simulator frames of training scenes: ensure_encoder,
             ensure_segmenter
  segmenter  the learned instance segmenters: regions classified by an MLP (regions,
             classifier; the default) or the per-pixel U-Net (model, training); metrics
  semantic   privileged features: the 7x7 grid of class occupancy from the instance map
  predicted  the same grid from the region segmenter's class probabilities (pixels only)
  masks      mask generators for OCL: OracleMasks, LearnedMasks, PrecomputedMasks
  features   extract_features: every trajectory's frames (+ DA variants) -> FeatureStore
  trainer    the small resumable training loop the learners share

CLI: `python -m moca_jax.perception --help`.
"""
