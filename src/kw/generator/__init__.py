"""The key-frame generator, CogVideoX image-to-video: the 3D VAE (``vae``), the text encoder (``text``), the
transformer, its loss, latent caching and sampling pipeline (``model``, ``latent_cache``) and the two training
stages ``train_vae`` and ``train_generator`` (``train``). Configs: ``kw.generator.config``."""
