"""Evaluation: frame quality (``quality``: PSNR, SSIM), the automated object-level judge (``judge``) and the
``evaluate`` stage logic (``evaluate``)."""
