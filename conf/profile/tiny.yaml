# @package _global_
# tiny (the default): small models trained from scratch on the CPU in minutes, on the embedded dataset
# (robosuite demos: 202 episodes, one camera rendered).
profile: tiny
simulate:
  backend: robosuite
  # Every one of the 27 (layout, goal) training pairs, 6 demos each, rather than 9 pairs x 18 demos: same number of
  # demos, and the generator sees each goal in every layout. Same generator (4000 steps), 40 held-out episodes,
  # key frames after the first: 17.46 dB / SSIM 0.692 (1 sampling step) and 15.92 / 0.647 (20 steps), against
  # 16.84 / 0.662 and 15.79 / 0.636 with 9 pairs (the first frame copied: 16.8 / 0.798).
  train_tasks: 27
  eval_tasks: 2
  demos_per_task: 6
  eval_demos_per_task: 5
  min_steps: 90
  max_steps: 400
  # Only the camera prepare reads (prepare.camera): the wrist camera cost a third of the simulation time (~6 of
  # 17 minutes) and the agent-view frames are byte-identical without it (tests/data/test_simulate.py).
  cameras: [agentview_rgb]
prepare:
  height: 64
  width: 64
rollout:
  # One sampling step: from pure noise the x0-predicting generator returns its estimate of the clean clip given the
  # first frame and the instruction, i.e. the conditional mean, the best an uncertain model can do for PSNR and
  # SSIM. More steps draw sharper samples that are more often wrong. Key frames after the first, 40 held-out
  # episodes (27-pair data, 4000 steps): 17.46 dB / SSIM 0.692 at 1 step, 15.92 / 0.647 at 20 (9-pair data: 16.84
  # at 1, 16.43 at 2, 16.06 at 5, 15.79 at 20).
  num_inference_steps: 1
  # No classifier-free guidance: on 8 held-out clips the default run's generator scored 14.65 dB at 1.0, 14.33 at
  # 2.0 and 13.83 at 4.0 (key frames vs truth; 20 steps); prompts of held-out tasks are unseen, and guidance
  # amplifies what the model reads into them. It also halves sampling (no unconditional pass).
  guidance_scale: 1.0
train_vae:
  model:
    # The per-frame patch VAE started from PCA (kw.generator.patch_vae): 4x4 pixels -> 16 numbers, 31 dB on
    # held-out key frames before training, where CogVideoX's 3D VAE at this size reached 21-23 dB after 4 minutes.
    kind: patch
    patch_size: 4
    latent_channels: 16
    mse_weight: 1.0
    clip_frames: 1
  loop:
    steps: 400
    batch_size: 16
train_generator:
  model:
    # 16x16x16 latents per key frame -> 4x4 tokens per 2 frames (144 tokens for 17 key frames). Each token holds
    # 512 latent numbers, more than the transformer's width (128): so it predicts x0 (v would have to carry the
    # noisy input through), and the residual from the repeated conditioning latent (the static scene is free).
    # Measured on 20 held-out clips after 800 steps: key frames 14.86 dB and first frame 29.4 dB with x0, 12.12
    # and 14.64 with v.
    patch_size: 4
    patch_size_t: 2
    image_conditioning: repeat
    residual: true
    prediction_type: sample
    # train_timesteps stays [0, 1000]. Training only t = 999, what one sampling step evaluates, fits the training
    # episodes far better and generalises worse (2000 steps, benchmarks/learning_curve.py's scoring; key-frame PSNR,
    # overall PSNR / SSIM, object accuracy): 6 demos per task, held in 21.88 dB, 19.52 / 0.758, 0.025 (all t: 19.53,
    # 18.35 / 0.725, 0), held out 16.83 dB, 16.08 / 0.673, 0.025 (all t: 17.37, 16.64 / 0.691, 0); [500, 1000): held in
    # 20.96, 19.22 / 0.747, held out 17.06, 16.21 / 0.673. Denoising every noise level regularises a model that has
    # 162 clips to learn from.
  loop:
    # 2000 steps (~6 min) keep the training stages within 15 minutes. 9-pair data, 20 sampling steps: 2000 steps
    # gave keyworld 14.93 dB / SSIM 0.612 (key frames 16.00), 4000 steps 15.38 / 0.636 (16.69).
    steps: 2000
train_gap:
  loop:
    steps: 1000  # 1500 took 5.6 minutes
train_interp:
  model:
    # Sized for 64x64 and for cost: fusion and features at 8 filters (the fusion runs once per in-between frame),
    # flow estimators at 16/32/32 (they run once per key-frame pair). On 40 held-out episodes, true key frames and
    # gaps: in-between frames 20.34 dB / SSIM 0.820 after 1000 steps (4.2 min), against 19.96 / 0.811 for
    # filters 16 after 500 steps (7.9 min); 0.20 s of interpolation per episode against 0.47. Filters 8 with flow
    # filters 8/16/16 (500 steps): 18.60 dB; filters 4: 18.14.
    filters: 8
    flow_filters: [16, 32, 32]
  loop:
    steps: 1000
