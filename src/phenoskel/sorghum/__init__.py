"""Sorghum panicles (thesis Ch. 3): seed instance segmentation on the 2D images (Sec. 3.3.1),
reconstruction, counting and the count regression.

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
- ``ab_metrics``     the unsupervised reconstruction metrics alpha-beta-MSE / alpha-beta-SSIM
                     (Sec. 3.4): the sampling function lambda, patch comparisons, Eq. 3.1-3.4
- ``cone_render``    the cloud points in a cone from a camera through a seed, splatted into its patch

The reconstruction (Sec. 3.3, 3.5; docs/sorghum_reconstruction.md), one module per step:

- ``view_selection``     the double ring thinned to views about 5 cm apart
- ``seed_points``        seed masks on the stereo points, the disparity and radius filters, seed centres, landmarks
- ``shift_prior``        pose priors refined by the mask-IoU shift (Fig. 3.6)
- ``seed_registration``  pairwise ICP on seed landmarks, Open3D pose graph (Levenberg-Marquardt)
- ``truth_checks``       pose error per view and seed-centre scatter on generated scans
- ``pipeline``           the wiring, result folder and ablations (``phenoskel sorghum run``)

Counting and the chapter's answer (Sec. 3.3.3, 3.6; docs/sorghum_counting.md):

- ``counting``           DBSCAN on the world seed centres, 3D Gaussian density, local maxima: the seed sites
- ``site_truth``         seed sites matched to the true seeds, misses by cause (generated scans)
- ``regression``         cross-validated count vs true count and seed weight (Fig. 3.15, 3.16)
- ``count_2d``           2D counts of four views 90 degrees apart against the 3D count (Fig. 3.17, 3.18)

The network itself is ``seed_unet`` of the segmentation model registry
(:class:`phenoskel.segmentation.models.SeedUNet`). See docs/sorghum_seeds.md and
docs/sorghum_metrics.md.
"""
