# @package _global_
# tiny (the default): small models trained from scratch on the CPU in minutes, on the embedded dataset (robosuite
# demos, one camera rendered). The measurements behind each value: docs/tiny-settings.md.
profile: tiny
simulate:
  backend: robosuite
  train_tasks: 9  # every training goal; each demo in an arrangement of its own
  eval_tasks: 2
  demos_per_task: 24  # 18 train; the first 3 are held in, the next 3 validate (prepare)
  eval_demos_per_task: 5
  min_steps: 90
  max_steps: 400
  cameras: [agentview_rgb]  # only the camera prepare reads: the wrist camera cost a third of the simulation
prepare:
  height: 64
  width: 64
  heldin_demos: 3  # the seen-task suite libero_90_heldin: training goals in new arrangements, 27 episodes
  validation_demos: 3  # libero_90_val: where designs are chosen, never reported as a result
rollout:
  num_inference_steps: 1  # one step from pure noise: the x0 model's conditional mean
  guidance_scale: 1.0  # no classifier-free guidance: it amplifies what the model reads into unseen prompts
train_vae:
  model:
    kind: patch  # per-frame 4x4 patches -> 16 numbers, started from PCA (kw.generator.patch_vae)
    patch_size: 4
    latent_channels: 16
    mse_weight: 1.0
    clip_frames: 1
  loop:
    steps: 400
    batch_size: 16
train_generator:
  model:
    # 4x4x2 patches of 16 channels, 512 numbers per token at width 128: x0 of the whole clip (not the residual from
    # the first frame, which left the object where it began), as a text-only prior + the transformer + a conv head
    patch_size: 4
    patch_size_t: 2
    image_conditioning: repeat
    prediction_type: sample
    text_prior: 32
    head_channels: 64
    head_film: true  # the head reads the prompt and the frame's index: it can tell which cube to take, and when
    condition_noise: 0.5  # fresh noise on the conditioning latents each step: a clip is not told by its first frame
    # what made the instruction's object move on seen tasks (docs/tiny-settings.md): prompts standardised on the
    # training set and pooled into the adaptive norms, every noise level weighed alike with 3/4 of the draws at
    # t = 999 (the one sampling step), the latents that move away from the first frame weighed up, and the moving
    # average of the weights written
    text_standardise: true
    pooled_text: true
    loss_weighting: x0
    pure_noise_share: 0.75
    change_weight: 3.0
    ema_decay: 0.999
  loop:
    steps: 2000
    lr: 1.0e-3
train_gap:
  loop:
    steps: 1000
train_interp:
  model:
    filters: 8  # the fusion runs once per in-between frame; the flow estimators once per pair
    flow_filters: [16, 32, 32]
  loop:
    steps: 1000
