# Every combination of mask source x descriptor source x registration method on the clutter
# scenes, one BOP results CSV each (poses/<method>-<masks>-<descriptors>.csv).
mask_sources: [none, maskrcnn, maskrcnn_slic, gt]
descriptor_sources: [don, oracle]
methods: [feature_icp, multilink]
max_images: 0
