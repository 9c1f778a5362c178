"""torchvision Mask R-CNN for one class (shoe): build, train (resumable, DDP under torchrun), load, predict.

Conventions, stated once:

- Images in code are (H, W, 3) uint8 RGB; the network sees (3, H, W) float32 in [0, 1] (it
  normalises with the ImageNet mean and std itself). Boxes are ``[x0, y0, x1, y1]`` float pixels,
  pixel centres at integers (COCO's convention). Masks are (H, W) bool at full image resolution.
- Labels: 0 background, 1 shoe (the COCO ``category_id`` 1).
- Training data is a COCO folder ``<split>/annotations.json`` + ``<split>/images/NNNNNN.png``
  (``file_name`` relative to the split folder, masks as RLE).
- The schedule counts iterations (one optimiser step over ``batch_size`` images, summed over all
  ranks). The lr of iteration ``it`` (0-based) is ``base_lr * w(it) * gamma ** #{s in lr_steps: s <= it}``
  with ``w`` rising linearly from ``warmup_factor`` to 1 over ``warmup_iterations``.
- Which images iteration ``it`` sees, their flips and colour jitter, are a pure function of ``(seed, it)``:
  a fresh permutation of the training set per epoch. Together with the torch RNG state saved in
  each checkpoint, a resumed run repeats an uninterrupted one step for step.
- ``step`` in logged metrics is the number of completed iterations.
- Files: ``out_dir/checkpoint.pt`` (model, optimizer, scheduler, iteration, RNG states, config)
  and ``out_dir/model.pt`` (``{"config": dict, "state_dict": ...}``), both written atomically and
  both loadable with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from pycocotools import mask as mask_utils
from torch import nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.ops import FeaturePyramidNetwork, MultiScaleRoIAlign
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool
from torchvision.ops.misc import FrozenBatchNorm2d
from tqdm import tqdm

from shoepose.checkpoints import resume_checkpoint, save_checkpoint
from shoepose.colour_jitter import jitter_colours
from shoepose.config import MaskRCNNConfig
from shoepose.devices import start_distributed, torch_device
from shoepose.errors import DataFileError
from shoepose.imagenet_backbone import (
    IMAGENET,
    INPUT_MEAN,
    INPUT_STD,
    VARIANTS,
    EfficientNetLiteTrunk,
    group_norm,
    imagenet_record,
)
from shoepose.io.images import read_rgb
from shoepose.io.torch_files import load_torch_file, save_torch_file

log = logging.getLogger(__name__)

NUM_CLASSES = 2  # background + shoe
CHECKPOINT_NAME = "checkpoint.pt"
MODEL_NAME = "model.pt"
# settings that change the network or what it computes: a model file must agree on all of them
ARCHITECTURE_KEYS = (
    "backbone",
    "norm",
    "fpn_channels",
    "mask_resolution",
    "mask_head_channels",
    "box_head_dim",
    "roi_sampling_ratio",
    "min_size",
    "max_size",
)
# settings a resumed run may change without changing its result
RESUME_FREE_KEYS = ("checkpoint_every", "log_every", "num_workers", "device")
# RoIs sampled per training image for the box and mask heads (torchvision: 512). With 1-7 shoes per
# image 64 (at most 16 positives) is plenty; measured on 2 CPU cores, ResNet-18-FPN, 4 images of
# 320x240: 512 -> 7.3 s/iteration, 128 -> 3.0, 64 -> 2.6 (the mask head runs on every positive).
ROI_BATCH_PER_IMAGE = 64
# detections kept per image (torchvision's and COCOeval's 100); the caller's score threshold keeps far fewer
DETECTIONS_PER_IMAGE = 100
# the strides of an EfficientNet-Lite backbone's maps that the FPN takes (anchors 32-256 px)
FPN_STRIDES = (8, 16, 32)
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)  # torchvision's ResNet


# --------------------------------------------------------------------------- the network


def _norm_layer(norm: str) -> Callable[[int], nn.Module]:
    return {"group_norm": group_norm, "batch_norm": nn.BatchNorm2d, "frozen_batch_norm": FrozenBatchNorm2d}[norm]


def _head_norm(norm: str) -> Callable[[int], nn.Module]:
    """The norm of the FPN and the mask head: batch norm with a trained trunk's batch norm, else group
    norm (a frozen trunk's statistics do not fit new layers; without a norm the pretrained maps'
    scale gives a mask loss of about 20 at the start)."""
    return nn.BatchNorm2d if norm == "batch_norm" else group_norm


class TrunkWithFPN(nn.Module):
    """An EfficientNet-Lite trunk (``body``) and a feature pyramid over its maps (``fpn``), with a
    max-pooled extra level for the RPN: what torchvision's ``MaskRCNN`` takes as its backbone."""

    def __init__(self, body: EfficientNetLiteTrunk, out_channels: int, norm_layer: Callable[[int], nn.Module]) -> None:
        super().__init__()
        self.body = body
        self.fpn = FeaturePyramidNetwork(
            body.channels, out_channels, extra_blocks=LastLevelMaxPool(), norm_layer=norm_layer
        )
        self.out_channels = out_channels

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.fpn(self.body(images))


def _backbone(cfg: MaskRCNNConfig) -> nn.Module:
    """Backbone + FPN: an EfficientNet-Lite (ImageNet weights with ``weights: imagenet``) over
    :data:`FPN_STRIDES`, or torchvision's ResNet-50-FPN (256 channels, random; the layout of
    torchvision's COCO Mask R-CNN checkpoints, which ``weights: <path>`` loads). From random weights
    (``weights: null``) every stage trains, whatever ``trainable_layers`` says."""
    trainable = cfg.trainable_layers if cfg.weights is not None else 5
    if cfg.backbone == "resnet50_fpn":
        if cfg.fpn_channels != 256:
            raise ValueError(f"maskrcnn.fpn_channels: resnet50_fpn has torchvision's 256, got {cfg.fpn_channels}")
        return resnet_fpn_backbone(
            backbone_name="resnet50", weights=None, norm_layer=_norm_layer(cfg.norm), trainable_layers=trainable
        )
    trunk = EfficientNetLiteTrunk(
        cfg.backbone,
        pretrained=cfg.weights == IMAGENET,
        return_strides=FPN_STRIDES,
        trainable_layers=trainable,
        norm=cfg.norm,
    )
    return TrunkWithFPN(trunk, cfg.fpn_channels, _head_norm(cfg.norm))


def build_maskrcnn(cfg: MaskRCNNConfig) -> MaskRCNN:
    """A Mask R-CNN for background + shoe, as ``cfg`` says, with the weights ``cfg.weights`` names.

    ``weights``: ``imagenet`` starts an EfficientNet-Lite backbone from the ImageNet checkpoint its
    package ships (checked, :mod:`shoepose.imagenet_backbone`); a path loads a local checkpoint
    (:func:`load_pretrained`); None starts from random weights. The network normalises its input
    with the statistics its backbone was trained with (ImageNet's for ResNet). Images are resized
    so the short side is ``min_size`` (long side at most ``max_size``), never to torchvision's
    800 px default. Anchors: one size per FPN level, 4x the level's stride, aspect ratios 0.5, 1,
    2. RoIAlign uses ``roi_sampling_ratio``; the mask branch pools ``mask_resolution / 2`` and its
    predictor upsamples x2 to ``mask_resolution``, after 3x3 convs of ``mask_head_channels``
    (torchvision: four of 256) with :func:`_head_norm`. The box head is two fully connected layers
    of ``box_head_dim`` (torchvision: 1024). The weights are channels-last.
    """
    if not cfg.mask_head_channels:
        raise ValueError("maskrcnn.mask_head_channels: expected at least one layer, got []")
    if cfg.mask_resolution % 2:
        raise ValueError(f"maskrcnn.mask_resolution: expected an even number, got {cfg.mask_resolution}")
    if cfg.weights == IMAGENET and cfg.backbone not in VARIANTS:
        raise ValueError(
            f"maskrcnn.weights = imagenet: ImageNet weights ship for {sorted(VARIANTS)}, not {cfg.backbone}; "
            "give a local checkpoint path instead"
        )
    backbone = _backbone(cfg)
    # FPN levels "0", "1", ... (RoIAlign pools from these) and "pool" (the RPN only)
    strides = [4, 8, 16, 32, 64] if cfg.backbone == "resnet50_fpn" else [*FPN_STRIDES, 2 * FPN_STRIDES[-1]]
    anchors = AnchorGenerator(tuple((4 * s,) for s in strides), ((0.5, 1.0, 2.0),) * len(strides))
    pooled = [str(level) for level in range(len(strides) - 1)]
    head_norm = _head_norm(cfg.norm)
    mean, std = (INPUT_MEAN, INPUT_STD) if cfg.backbone in VARIANTS else (IMAGENET_MEAN, IMAGENET_STD)
    box_resolution = 7
    model = MaskRCNN(
        backbone,
        num_classes=None,  # set by box_predictor
        min_size=cfg.min_size,
        max_size=cfg.max_size,
        image_mean=list(mean),
        image_std=list(std),
        rpn_anchor_generator=anchors,
        rpn_batch_size_per_image=cfg.rpn_batch_size_per_image,
        rpn_post_nms_top_n_train=cfg.rpn_post_nms_top_n_train,
        rpn_post_nms_top_n_test=cfg.rpn_post_nms_top_n_test,
        box_batch_size_per_image=ROI_BATCH_PER_IMAGE,
        box_detections_per_img=DETECTIONS_PER_IMAGE,
        box_roi_pool=MultiScaleRoIAlign(pooled, output_size=box_resolution, sampling_ratio=cfg.roi_sampling_ratio),
        box_head=TwoMLPHead(backbone.out_channels * box_resolution**2, cfg.box_head_dim),
        box_predictor=FastRCNNPredictor(cfg.box_head_dim, NUM_CLASSES),
        mask_roi_pool=MultiScaleRoIAlign(
            pooled, output_size=cfg.mask_resolution // 2, sampling_ratio=cfg.roi_sampling_ratio
        ),
        mask_head=MaskRCNNHeads(backbone.out_channels, list(cfg.mask_head_channels), 1, norm_layer=head_norm),
        mask_predictor=MaskRCNNPredictor(cfg.mask_head_channels[-1], cfg.mask_head_channels[-1], NUM_CLASSES),
    )
    if cfg.weights not in (None, IMAGENET):
        load_pretrained(model, Path(cfg.weights))
    # channels-last convolutions: a demo training iteration (4 images, 2 CPU cores) 0.71 s against 0.87 s
    return model.to(memory_format=torch.channels_last)


def load_pretrained(model: MaskRCNN, path: Path) -> None:
    """Copy into ``model`` every tensor of a local torchvision checkpoint whose name and shape match.

    ``path`` holds a state dict of a torchvision (COCO) Mask R-CNN, of an ImageNet ResNet classifier
    (mapped onto ``backbone.body``), or one of our model/checkpoint files.
    Class-specific heads and anything else of another shape are skipped; both lists are logged.
    """
    source = load_torch_file(path)  # a local file only: nothing is ever downloaded
    if isinstance(source.get("state_dict", source.get("model")), dict):
        source = source.get("state_dict", source.get("model"))
    if not all(isinstance(v, torch.Tensor) for v in source.values()):
        raise DataFileError(path, "expected a state dict (names -> tensors)")
    if not any(key.startswith("backbone.") for key in source):  # an ImageNet classifier
        source = {"backbone.body." + key.removeprefix("features."): value for key, value in source.items()}
    target = model.state_dict()
    loaded = {k: v for k, v in source.items() if k in target and target[k].shape == v.shape}
    if not loaded:
        raise DataFileError(path, "no tensor in it matches this model's names and shapes (wrong backbone?)")
    skipped = sorted(set(target) - set(loaded))
    model.load_state_dict(loaded, strict=False)
    log.info("%s: loaded %d of %d tensors; skipped (kept random init): %s", path, len(loaded), len(target), skipped)


# --------------------------------------------------------------------------- the data


class CocoInstances:
    """A COCO instance folder as (image, target) pairs for torchvision's Mask R-CNN.

    ``sample(i, flip, jitter)`` gives a (3, H, W) float32 image in [0, 1] and a target with ``boxes``
    (N, 4) float32 xyxy pixels, ``labels`` (N,) int64 (all 1) and ``masks`` (N, H, W) uint8; the image
    flipped horizontally when ``flip``, its colours jittered with the generator ``jitter`` when it is
    not None. Annotations with an empty box or mask are dropped.
    """

    def __init__(self, split_dir: Path) -> None:
        self.split_dir = Path(split_dir)
        path = self.split_dir / "annotations.json"
        try:
            data = json.loads(path.read_text())
            self.images = sorted(data["images"], key=lambda image: image["id"])
            annotations = data["annotations"]
        except FileNotFoundError:
            raise DataFileError(path, "COCO annotations file not found") from None
        except (ValueError, KeyError, TypeError) as error:
            raise DataFileError(path, f"not a COCO instances file ({error!r})") from None
        if not self.images:
            raise DataFileError(path, "has no images")
        self.annotations: dict[int, list[dict]] = {image["id"]: [] for image in self.images}
        for annotation in annotations:
            if annotation["image_id"] not in self.annotations:
                raise DataFileError(path, f"annotation {annotation['id']} names unknown image {annotation['image_id']}")
            if annotation.get("iscrowd", 0) == 0:
                self.annotations[annotation["image_id"]].append(annotation)

    def __len__(self) -> int:
        return len(self.images)

    def sample(
        self, index: int, flip: bool, jitter: np.random.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        image = self.images[index]
        rgb = read_rgb(self.split_dir / image["file_name"])
        if jitter is not None:
            rgb = jitter_colours(rgb, jitter)
        height, width = rgb.shape[:2]
        masks, boxes = [], []
        for annotation in self.annotations[image["id"]]:
            x, y, w, h = annotation["bbox"]
            mask = mask_utils.decode(annotation["segmentation"])
            if w < 1 or h < 1 or mask.shape != (height, width) or not mask.any():
                continue
            masks.append(mask)
            boxes.append([x, y, x + w, y + h])
        masks_array = np.stack(masks) if masks else np.zeros((0, height, width), np.uint8)
        boxes_array = np.asarray(boxes, np.float32).reshape(-1, 4)
        if flip:
            rgb, masks_array = rgb[:, ::-1], masks_array[:, :, ::-1]
            boxes_array[:, [0, 2]] = width - boxes_array[:, [2, 0]]
        target = {
            "boxes": torch.from_numpy(boxes_array),
            "labels": torch.ones(len(boxes_array), dtype=torch.int64),
            "masks": torch.from_numpy(np.ascontiguousarray(masks_array)),
        }
        return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255), target


def batch_plan(
    num_images: int, batch_size: int, seed: int, iteration: int, colour_jitter_prob: float = 0.0
) -> list[tuple[int, bool, np.random.Generator | None]]:
    """(image index, horizontal flip, colour jitter generator or None) for each image of ``iteration``'s global batch.

    Position ``p = iteration * batch_size + j`` is image ``perm_e[p mod n]`` of epoch ``e = p // n``,
    each epoch a permutation drawn from ``(seed, e)``; flips and whether to jitter are drawn from
    ``(seed, iteration)``, the jitter itself from ``(seed, iteration, j)``.
    """
    plan = []
    flips = np.random.default_rng([seed, 1, iteration]).random(batch_size) < 0.5
    jittered = np.random.default_rng([seed, 2, iteration]).random(batch_size) < colour_jitter_prob
    for j in range(batch_size):
        epoch, position = divmod(iteration * batch_size + j, num_images)
        order = np.random.default_rng([seed, 0, epoch]).permutation(num_images)
        jitter = np.random.default_rng([seed, 3, iteration, j]) if jittered[j] else None
        plan.append((int(order[position]), bool(flips[j]), jitter))
    return plan


class _IterationBatches(torch.utils.data.Dataset):
    """Item ``i`` is this rank's share of the batch of iteration ``start + i`` (for a DataLoader)."""

    def __init__(self, data: CocoInstances, cfg: MaskRCNNConfig, start: int, rank: int, world: int) -> None:
        self.data, self.cfg, self.start, self.rank, self.world = data, cfg, start, rank, world

    def __len__(self) -> int:
        return self.cfg.iterations - self.start

    def __getitem__(self, i: int) -> list[tuple[torch.Tensor, dict[str, torch.Tensor]]]:
        plan = batch_plan(
            len(self.data), self.cfg.batch_size, self.cfg.seed, self.start + i, self.cfg.colour_jitter_prob
        )
        return [self.data.sample(index, flip, jitter) for index, flip, jitter in plan[self.rank :: self.world]]


def _as_list(batch: list) -> list:
    return batch


# --------------------------------------------------------------------------- training


def lr_factor(cfg: MaskRCNNConfig, iteration: int) -> float:
    """The lr of ``iteration`` (0-based) divided by ``base_lr``: linear warm-up, then step decay."""
    warmup = 1.0
    if iteration < cfg.warmup_iterations:
        alpha = iteration / cfg.warmup_iterations
        warmup = cfg.warmup_factor * (1 - alpha) + alpha
    return warmup * cfg.gamma ** bisect.bisect_right(sorted(cfg.lr_steps), iteration)


def _config_dict(cfg: MaskRCNNConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def _differing(stored: dict[str, Any], cfg: MaskRCNNConfig, keys: Sequence[str]) -> list[str]:
    wanted = _config_dict(cfg)
    return [
        f"{key} (file {stored.get(key)!r}, config {wanted[key]!r})" for key in keys if stored.get(key) != wanted[key]
    ]


def train_maskrcnn(cfg: MaskRCNNConfig, coco_dir: Path, out_dir: Path, run: Any = None) -> dict[str, float]:
    """Train on the COCO split folder ``coco_dir``; write ``out_dir/checkpoint.pt`` and ``model.pt``.

    SGD (momentum, weight decay), the warm-up + step schedule of :func:`lr_factor`, gradient-norm
    clipping at ``grad_clip_norm``, random horizontal flips and colour jitter (``colour_jitter_prob``). A ``checkpoint.pt`` already in
    ``out_dir`` is resumed (its config must agree with ``cfg`` except for
    :data:`RESUME_FREE_KEYS`). ``run`` (a :class:`~shoepose.tracking.StageRun`) gets each loss,
    ``loss`` (their sum) and ``lr`` every ``log_every`` iterations. Under ``torchrun``
    (WORLD_SIZE > 1) it trains with DistributedDataParallel, each rank taking its share of every
    batch; only rank 0 writes files and logs.

    Returns the mean of each loss over the last (up to) 20 iterations of this call, ``iterations``
    (the final iteration count), ``seconds`` (wall time of this call's iterations) and
    ``images_per_second`` (over all ranks).
    """
    coco_dir, out_dir = Path(coco_dir), Path(out_dir)
    rank, world, local_rank, started = start_distributed()
    try:
        if cfg.batch_size < world:
            raise ValueError(f"maskrcnn.batch_size {cfg.batch_size} is smaller than the world size {world}")
        return _train(
            cfg,
            coco_dir,
            out_dir,
            run if rank == 0 else None,
            rank,
            world,
            torch_device(cfg.device, "maskrcnn.device", local_rank),
        )
    finally:
        if started:
            dist.destroy_process_group()


def _optimizer(cfg: MaskRCNNConfig, model: nn.Module) -> torch.optim.Optimizer:
    """SGD with momentum (the report's), or AdamW (beta1 = ``momentum``), both with ``weight_decay``,
    over the parameters that train (a frozen backbone stage's are left out)."""
    parameters = [p for p in model.parameters() if p.requires_grad]
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(parameters, lr=cfg.base_lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    return torch.optim.AdamW(parameters, lr=cfg.base_lr, betas=(cfg.momentum, 0.999), weight_decay=cfg.weight_decay)


def _train(cfg, coco_dir: Path, out_dir: Path, run, rank: int, world: int, device: torch.device) -> dict[str, float]:
    data = CocoInstances(coco_dir)
    torch.manual_seed(cfg.seed)  # the same initial weights on every rank
    model = build_maskrcnn(cfg).to(device)
    imagenet = imagenet_record(model.backbone.body)
    if run is not None and imagenet is not None:
        run.log_params({"imagenet_weights": imagenet})
    optimizer = _optimizer(cfg, model)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, partial(lr_factor, cfg))
    torch.manual_seed(cfg.seed + rank)  # the samplers of the RPN and RoI heads
    start = 0
    checkpoint_path = out_dir / CHECKPOINT_NAME
    if checkpoint_path.exists():
        start = resume_checkpoint(
            checkpoint_path, _config_dict(cfg), RESUME_FREE_KEYS, model, optimizer, scheduler, "Mask R-CNN"
        )
        log.info("%s: resuming at iteration %d of %d", checkpoint_path, start, cfg.iterations)
    trained = model
    if world > 1:
        if cfg.norm == "batch_norm":
            model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
        trained = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    loader = torch.utils.data.DataLoader(  # its own generator: starting it leaves the torch RNG alone
        _IterationBatches(data, cfg, start, rank, world),
        batch_size=None,
        shuffle=False,
        num_workers=cfg.num_workers,
        collate_fn=_as_list,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    recent: list[dict[str, float]] = []
    model.train()
    began = time.perf_counter()
    bar = tqdm(loader, desc="train_maskrcnn", initial=start, total=cfg.iterations, disable=rank != 0, unit="it")
    for it, batch in enumerate(bar, start=start):
        images = [image.to(device) for image, _ in batch]
        targets = [{k: v.to(device) for k, v in target.items()} for _, target in batch]
        losses = trained(images, targets)
        total = sum(losses.values())
        if not torch.isfinite(total):
            raise FloatingPointError(f"iteration {it}: non-finite loss { ({k: float(v) for k, v in losses.items()}) }")
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
        lr = optimizer.param_groups[0]["lr"]
        optimizer.step()
        scheduler.step()
        values = {name: float(value.detach()) for name, value in losses.items()} | {"loss": float(total.detach())}
        recent = (recent + [values])[-20:]
        bar.set_postfix(loss=f"{values['loss']:.3f}", lr=f"{lr:.2g}")
        done = it + 1
        if run is not None and done % cfg.log_every == 0:
            run.log_metrics(values | {"lr": lr}, step=done)
        if rank == 0 and (done % cfg.checkpoint_every == 0 or done == cfg.iterations):
            save_checkpoint(checkpoint_path, _config_dict(cfg), model, optimizer, scheduler, done)
    seconds = time.perf_counter() - began
    bar.close()
    if rank == 0:
        stored = {"config": _config_dict(cfg), "state_dict": model.state_dict()}
        save_torch_file(out_dir / MODEL_NAME, stored | ({"imagenet_weights": imagenet} if imagenet else {}))
    if world > 1:
        dist.barrier()
    metrics = {name: float(np.mean([r[name] for r in recent])) for name in recent[0]} if recent else {}
    return metrics | {
        "iterations": float(cfg.iterations),
        "seconds": seconds,
        "images_per_second": (cfg.iterations - start) * cfg.batch_size / seconds if seconds > 0 else 0.0,
    }


# --------------------------------------------------------------------------- loading and prediction


def load_maskrcnn(model_path: Path, expected_cfg: MaskRCNNConfig | None = None) -> tuple[MaskRCNN, MaskRCNNConfig]:
    """The model stored in ``model_path`` (on the CPU, eval mode) and the config it was trained with.

    DataFileError when the file is missing or corrupt, or when its config differs from
    ``expected_cfg`` in any of :data:`ARCHITECTURE_KEYS` (the message names them).
    """
    model_path = Path(model_path)
    stored = load_torch_file(model_path)
    if not isinstance(stored.get("config"), dict) or not isinstance(stored.get("state_dict"), dict):
        raise DataFileError(model_path, "expected {'config': dict, 'state_dict': dict}")
    fields = {f.name for f in dataclasses.fields(MaskRCNNConfig)}
    if set(stored["config"]) != fields:
        raise DataFileError(model_path, f"stored config has keys {sorted(stored['config'])}, expected {sorted(fields)}")
    if expected_cfg is not None:
        differing = _differing(stored["config"], expected_cfg, ARCHITECTURE_KEYS)
        if differing:
            raise DataFileError(model_path, f"model was trained with another architecture: {', '.join(differing)}")
    cfg = MaskRCNNConfig(**(stored["config"] | {"weights": None}))
    model = build_maskrcnn(cfg)
    try:
        model.load_state_dict(stored["state_dict"])
    except RuntimeError as error:
        raise DataFileError(model_path, f"weights do not fit the stored config ({error})") from None
    return model.eval(), MaskRCNNConfig(**stored["config"])


@dataclass
class Detection:
    """One predicted shoe: ``score`` in [0, 1], ``box_xyxy`` (4,) float pixels, ``mask`` (H, W) bool."""

    score: float
    box_xyxy: np.ndarray
    mask: np.ndarray


def _check_rgb(rgb: Any, name: str) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        got = f"shape {rgb.shape}, dtype {rgb.dtype}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ValueError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {got}")


def predict_batch(
    model: MaskRCNN, images: Sequence[np.ndarray], score_threshold: float, mask_threshold: float
) -> list[list[Detection]]:
    """:func:`predict` for several images in one forward pass (sizes may differ)."""
    for i, rgb in enumerate(images):
        _check_rgb(rgb, f"images[{i}]")
    device = next(model.parameters()).device
    model.eval()
    # torchvision drops boxes scoring at or below the threshold before NMS, so no mask is computed for them
    default_threshold, model.roi_heads.score_thresh = model.roi_heads.score_thresh, score_threshold
    try:
        with torch.inference_mode():
            tensors = [
                torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(2, 0, 1).float().div_(255)
                for rgb in images
            ]
            outputs = model(tensors)
    finally:
        model.roi_heads.score_thresh = default_threshold
    results = []
    for output in outputs:
        scores = output["scores"].cpu().numpy()
        boxes = output["boxes"].cpu().numpy().astype(np.float64)
        masks = (output["masks"][:, 0] >= mask_threshold).cpu().numpy()
        results.append([Detection(float(scores[i]), boxes[i], masks[i]) for i in np.argsort(-scores, kind="stable")])
    return results


def mask_iou_matrix(masks_a: Sequence[np.ndarray], masks_b: Sequence[np.ndarray]) -> np.ndarray:
    """The IoU (A, B) float64 of every pair of ``masks_a`` (A of (H, W) bool) and ``masks_b`` (B of
    (H, W) bool); 0 where both masks are empty."""
    if not len(masks_a) or not len(masks_b):
        return np.zeros((len(masks_a), len(masks_b)))
    a = np.stack([m.reshape(-1) for m in masks_a]).astype(np.float64)
    b = np.stack([m.reshape(-1) for m in masks_b]).astype(np.float64)
    intersection = a @ b.T
    union = a.sum(1)[:, None] + b.sum(1)[None, :] - intersection
    return np.divide(intersection, union, out=np.zeros_like(union), where=union > 0)


def drop_duplicates(detections: Sequence[Detection], max_mask_iou: float) -> list[Detection]:
    """``detections`` (best first) less each one whose mask has an IoU above ``max_mask_iou`` with
    that of a better-scoring detection kept before it (mask non-maximum suppression); all when 1."""
    if not 0 < max_mask_iou <= 1:
        raise ValueError(f"max_mask_iou: expected a value in (0, 1], got {max_mask_iou}")
    iou = mask_iou_matrix([d.mask for d in detections], [d.mask for d in detections])
    kept: list[int] = []
    for i in range(len(detections)):
        if all(iou[i, k] <= max_mask_iou for k in kept):
            kept.append(i)
    return [detections[i] for i in kept]


def predict(model: MaskRCNN, rgb: np.ndarray, score_threshold: float, mask_threshold: float) -> list[Detection]:
    """The shoes in one (H, W, 3) uint8 RGB image scoring above ``score_threshold``, best first
    (at most :data:`DETECTIONS_PER_IMAGE`).

    Each mask is the full-resolution mask probability at least ``mask_threshold``; [] when none.
    """
    return predict_batch(model, [rgb], score_threshold, mask_threshold)[0]
