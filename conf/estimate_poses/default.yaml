# Every mask source x descriptor source x method on the clutter scenes, one BOP results CSV each.
mask_sources: [none, maskrcnn, maskrcnn_slic, gt]  # none: the whole depth image; gt: the true visible masks
descriptor_sources: [don, oracle]  # oracle: the renderer's object coordinates, an upper bound
methods: [feature_icp, multilink]
max_images: 0  # clutter images used, at most (0: all)
