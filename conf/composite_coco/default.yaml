# The report's Algorithm 2: masked single-shoe images pasted over the first; val from the held-out shoes' scenes.
num_train: 2000  # train composites
num_val: 300  # val composites
instances_range: [1, 7]  # single-shoe images per composite, drawn uniformly
val_scene_fraction: 0.25  # last share of the single-shoe scenes (held-out shoes) the val composites come from
min_visible_fraction: 0.1  # an instance keeping less of its pasted pixels gets no annotation
max_shift: 1.0  # pasted shoes move by up to this share of their room in the image
photo_backgrounds: 0.3  # share of train composites pasted over a real photo
photo_negatives: 1000  # shoe-free photo views added to train
seed: 3
