# The report's Algorithm 2: draw instances_range single-shoe images (uniformly), the first is the
# background, paste the masked pixels of the others over it in order. Val composites come from the
# last val_scene_fraction of the single-shoe scenes (which show held-out shoes), train from the rest.
num_train: 2000
num_val: 300
instances_range: [1, 7]
val_scene_fraction: 0.25
min_visible_fraction: 0.1
max_shift: 1.0  # pasted shoes move by up to this share of their room in the image
photo_backgrounds: 0.3  # share of train composites pasted over a real photo
photo_negatives: 1000  # shoe-free photo views added to train
seed: 3
