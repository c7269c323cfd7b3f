"""Sorghum panicles (thesis Ch. 3): seed instance segmentation on the 2D images (Sec. 3.3.1).

One flat module per step:

- ``seed_data``      labelled seed images (image + uint16 instance map folders, scans), the ten
                     training images spread over the species, held-out species / panicle splits
- ``seed_decode``    training targets (seed / boundary / background + normalised centre distance)
                     and their decoding by markers + watershed into seeds with a confidence
- ``seed_model``     the network's maps and its checkpoint files (task ``sorghum_seeds``), the shipped model
- ``seed_roi``       the lit part of a flash-on-black image, the only part segmented
- ``seed_tiles``     120x90-tile inference with the IoU / confidence merge, or whole-image inference
- ``seed_baseline``  the classical baseline: brightness threshold + h-maxima + watershed
- ``seed_metrics``   instance precision / recall / F1 at IoU 0.5, mean IoU, count error, touching-seed
                     F1, confidence calibration (reliability table, ECE)
- ``seed_train``     training on a few labelled images with augmentation, decoding tuned on validation
- ``seed_eval``      ``make_segmenter`` (image -> seeds with calibrated confidences), scoring a
                     segmenter on labelled images, writing predictions

The network itself is ``seed_unet`` of the segmentation model registry
(:class:`phenoskel.segmentation.models.SeedUNet`). See docs/sorghum_seeds.md.
"""
