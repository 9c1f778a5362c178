"""The Dense Object Net: an RGB image to a per-pixel descriptor image.

Conventions, stated once:

- Images in code are (H, W, 3) uint8 RGB; descriptor images are (H, W, D) float32, one D-vector
  per pixel, at the input's resolution. D is ``descriptor_dim``, plus 3 with ``object_coordinates``:
  the last three channels then estimate the class frame's object coordinates of the pixel's surface
  point in units of ``coordinate_unit_m`` (:mod:`shoepose.descriptors.coordinate_loss`). A network
  trained on object crops (``crop_size`` > 0) describes the pixels of one object's crop box and is
  NaN elsewhere (:func:`compute_descriptors`). The coordinate channels are trained towards
  ``BACKGROUND_COORDINATES_M`` on every background pixel, so their distance from it tells a shoe's
  pixel from the background's (:func:`foreground_pixels`).
  Batched tensors are (B, 3, H, W) in, (B, D, H, W) out.
- The network normalises its input itself, so callers pass raw [0, 1] RGB: a ResNet with DON's
  image statistics (``DON_IMAGE_MEAN``, ``DON_IMAGE_STD``, per channel, of RGB in [0, 1]), an
  EfficientNet-Lite with those its ImageNet weights expect (:mod:`shoepose.imagenet_backbone`).
- Files: ``model.pt`` is ``{"config": dict, "state_dict": ...}``, loadable with
  ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torchvision
from torch import nn
from torch.nn import functional as F

from shoepose.config import DescriptorsConfig
from shoepose.descriptors.coordinate_loss import BACKGROUND_COORDINATES_M
from shoepose.descriptors.crops import crop_image, crop_to_image, mask_box
from shoepose.errors import DataFileError
from shoepose.imagenet_backbone import IMAGENET, INPUT_MEAN, INPUT_STD, VARIANTS, EfficientNetLiteTrunk, imagenet_record
from shoepose.io.torch_files import load_torch_file, save_torch_file

# the mean and standard deviation of RGB in [0, 1] over DON's training images (its constants.py)
DON_IMAGE_MEAN = (0.5573105812072754, 0.37420374155044556, 0.37020164728164673)
DON_IMAGE_STD = (0.24336038529872894, 0.2987397611141205, 0.31875079870224)
FPN_CHANNELS = 128
# settings that change the network or what it computes: a model file must agree on all of them
ARCHITECTURE_KEYS = ("backbone", "decoder", "descriptor_dim", "crop_size", "object_coordinates")
FPN_STRIDES = (8, 16, 32)  # the maps the fpn decoder sums
COORDINATE_CHANNELS = 3  # the object-coordinate channels after the descriptor_dim contrastive ones


def descriptor_channels(descriptor_dim: int, object_coordinates: bool) -> int:
    """D, the channels of a descriptor image: ``descriptor_dim``, plus the coordinate channels."""
    return descriptor_dim + (COORDINATE_CHANNELS if object_coordinates else 0)


class DenseDescriptorNet(nn.Module):
    """A backbone to stride-8 features, a 1x1 head to D channels, bilinear upsampling to the input size.

    D = ``descriptor_dim``, plus :data:`COORDINATE_CHANNELS` with ``object_coordinates``.

    ``backbone``: a torchvision ResNet, or an EfficientNet-Lite (:data:`VARIANTS`; ``fpn`` only)
    whose ImageNet weights load with ``pretrained``, with ``trunk_norm`` (see
    :class:`~shoepose.imagenet_backbone.EfficientNetLiteTrunk`) and its last ``trainable_layers``
    stride groups trained. ``decoder="dilated"`` (DON's): ResNet
    layers 3 and 4 dilated, so every layer after layer 2 runs at stride 8. ``decoder="fpn"``: the
    maps at :data:`FPN_STRIDES`, 1x1 lateral convs to ``FPN_CHANNELS``, a top-down sum with
    bilinear upsampling, one 3x3 conv.

    ``coordinate_unit_m``: the unit of the coordinate channels (it changes no weight).

    ``forward`` takes (B, 3, H, W) float RGB in [0, 1] and returns (B, D, H, W) descriptors.
    """

    def __init__(
        self,
        backbone: str,
        descriptor_dim: int,
        decoder: str = "dilated",
        crop_size: int = 0,
        object_coordinates: bool = False,
        trunk_norm: str = "batch_norm",
        pretrained: bool = False,
        trainable_layers: int = 5,
        coordinate_unit_m: float = 1.0,
    ) -> None:
        super().__init__()
        self.crop_size = crop_size
        self.object_coordinates, self.coordinate_unit_m = object_coordinates, coordinate_unit_m
        channels = descriptor_channels(descriptor_dim, object_coordinates)
        if decoder not in ("dilated", "fpn"):
            raise ValueError(f"decoder: expected 'dilated' or 'fpn', got {decoder!r}")
        if backbone in VARIANTS and decoder != "fpn":
            raise ValueError(f"decoder: {backbone} has no dilated form; expected 'fpn', got {decoder!r}")
        if pretrained and backbone not in VARIANTS:
            raise ValueError(f"pretrained: ImageNet weights ship for {sorted(VARIANTS)}, not {backbone}")
        self.decoder = decoder
        mean, std = DON_IMAGE_MEAN, DON_IMAGE_STD
        if backbone in VARIANTS:
            self.body = EfficientNetLiteTrunk(backbone, pretrained, FPN_STRIDES, trainable_layers, trunk_norm)
            widths, mean, std = self.body.channels, INPUT_MEAN, INPUT_STD
        else:
            resnet = (
                _dilated_resnet(backbone)
                if decoder == "dilated"
                else getattr(torchvision.models, backbone)(weights=None)
            )
            self.body = _ResNetBody(resnet, all_strides=decoder == "fpn")
            widths = [planes * resnet.layer1[0].expansion for planes in (128, 256, 512)]  # layers 2-4
        if decoder == "dilated":
            self.head = nn.Conv2d(widths[-1], channels, kernel_size=1)
        else:
            self.lateral = nn.ModuleList(nn.Conv2d(width, FPN_CHANNELS, kernel_size=1) for width in widths)
            self.smooth = nn.Sequential(
                nn.Conv2d(FPN_CHANNELS, FPN_CHANNELS, kernel_size=3, padding=1, bias=False),
                nn.BatchNorm2d(FPN_CHANNELS),
                nn.ReLU(inplace=True),
            )
            self.head = nn.Conv2d(FPN_CHANNELS, channels, kernel_size=1)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        if rgb.ndim != 4 or rgb.shape[1] != 3:
            raise ValueError(f"expected a (B, 3, H, W) image batch, got shape {tuple(rgb.shape)}")
        stages = list(self.body((rgb - self.mean) / self.std).values())
        features = stages[-1]
        if self.decoder == "fpn":
            features = self.lateral[-1](stages[-1])
            for lateral, stage in zip(reversed(self.lateral[:-1]), reversed(stages[:-1])):
                upsampled = F.interpolate(features, size=stage.shape[-2:], mode="bilinear", align_corners=False)
                features = lateral(stage) + upsampled
            features = self.smooth(features)
        return F.interpolate(self.head(features), size=rgb.shape[-2:], mode="bilinear", align_corners=False)


class _ResNetBody(nn.Sequential):
    """A ResNet's stem and layers 1-4; returns the maps of layers 2-4 (``all_strides``) or layer 4's."""

    def __init__(self, resnet: torchvision.models.ResNet, all_strides: bool) -> None:
        super().__init__(
            resnet.conv1,
            resnet.bn1,
            resnet.relu,
            resnet.maxpool,
            resnet.layer1,
            resnet.layer2,
            resnet.layer3,
            resnet.layer4,
        )
        self.all_strides = all_strides

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        stages = {}
        for i, module in enumerate(self):
            x = module(x)
            if i >= 5 and (self.all_strides or i == 7):  # layers 2, 3, 4
                stages[str(len(stages))] = x
        return stages


def _dilated_resnet(backbone: str) -> torchvision.models.ResNet:
    """A randomly initialised ResNet with layers 3 and 4 at stride 1, dilation 2 and 4 (stride 8).

    torchvision dilates bottleneck ResNets (50) itself; the BasicBlock ones (18, 34) are converted
    here the same way: a stage's first conv keeps the previous stage's dilation.
    """
    if backbone == "resnet50":
        return torchvision.models.resnet50(weights=None, replace_stride_with_dilation=[False, True, True])
    resnet = getattr(torchvision.models, backbone)(weights=None)
    for layer, dilation in ((resnet.layer3, 2), (resnet.layer4, 4)):
        for i, block in enumerate(layer):
            for conv in (block.conv1, block.conv2):
                conv.stride = (1, 1)
                conv.dilation = conv.padding = (dilation, dilation)
            if i == 0:  # the first conv of the stage keeps the previous dilation, as torchvision does
                block.conv1.dilation = block.conv1.padding = (dilation // 2, dilation // 2)
            if block.downsample is not None:
                block.downsample[0].stride = (1, 1)
    return resnet


def build_descriptor_net(cfg: DescriptorsConfig) -> DenseDescriptorNet:
    """The network of ``cfg``. ``cfg.weights``: ``imagenet`` starts an EfficientNet-Lite from the
    ImageNet checkpoint its package ships (checked, :mod:`shoepose.imagenet_backbone`); a path to a
    local torchvision ImageNet ResNet file initialises a ResNet; None is a random start. Nothing is
    ever downloaded."""
    if cfg.weights == IMAGENET and cfg.backbone not in VARIANTS:
        raise ValueError(
            f"descriptors.weights = imagenet: ImageNet weights ship for {sorted(VARIANTS)}, not {cfg.backbone}; "
            "give a local checkpoint path instead"
        )
    if cfg.weights not in (None, IMAGENET) and cfg.backbone in VARIANTS:
        raise ValueError(f"descriptors.weights: {cfg.backbone} starts from imagenet or null, got {cfg.weights!r}")
    model = _network(dataclasses.asdict(cfg), pretrained=cfg.weights == IMAGENET)
    if cfg.weights not in (None, IMAGENET):
        _load_backbone(model, Path(cfg.weights))
    return model


def _network(cfg: dict[str, Any], pretrained: bool) -> DenseDescriptorNet:
    """The architecture of ``cfg`` (a config as a dict, or a model file's stored one); the trunk's
    ImageNet weights loaded with ``pretrained``. A trunk that started from ImageNet keeps its batch
    norms frozen, so a stored network is rebuilt with frozen ones whenever its weights were ``imagenet``."""
    return DenseDescriptorNet(
        cfg["backbone"],
        cfg["descriptor_dim"],
        cfg["decoder"],
        cfg["crop_size"],
        cfg["object_coordinates"],
        trunk_norm="frozen_batch_norm" if cfg["weights"] == IMAGENET else "batch_norm",
        pretrained=pretrained,
        trainable_layers=cfg["trainable_layers"],
        coordinate_unit_m=cfg["coordinate_unit_m"],
    )


def _load_backbone(model: DenseDescriptorNet, path: Path) -> None:
    state = load_torch_file(path)
    state = state.get("state_dict", state)
    names = {"conv1": "0", "bn1": "1", "layer1": "4", "layer2": "5", "layer3": "6", "layer4": "7"}
    mapped = {}
    for key, value in state.items():
        prefix, _, rest = key.partition(".")
        if prefix in names and isinstance(value, torch.Tensor):
            mapped[f"{names[prefix]}.{rest}"] = value
    target = model.body.state_dict()
    if set(mapped) != set(target) or any(mapped[k].shape != v.shape for k, v in target.items()):
        raise DataFileError(
            path,
            f"expected a torchvision ImageNet {type(model).__name__} backbone state dict matching the configured ResNet",
        )
    model.body.load_state_dict(mapped)


def save_descriptor_net(path: Path, model: DenseDescriptorNet, cfg: DescriptorsConfig) -> None:
    """Write ``{"config", "state_dict"}`` atomically to ``path``, and ``imagenet_weights`` (package,
    file, sha256) when the trunk started from an ImageNet checkpoint."""
    imagenet = imagenet_record(model.body)
    stored = {"config": dataclasses.asdict(cfg), "state_dict": model.state_dict()}
    save_torch_file(path, stored | ({"imagenet_weights": imagenet} if imagenet else {}))


def load_descriptor_net(path: Path, expected_cfg: DescriptorsConfig | None = None) -> DenseDescriptorNet:
    """The network stored in ``path`` (CPU, eval mode).

    DataFileError when the file is missing or corrupt, or was trained with another architecture
    (:data:`ARCHITECTURE_KEYS`) than ``expected_cfg`` (the message names them). A file written
    before ``object_coordinates`` or ``trainable_layers`` existed is a network without the one and
    with every stride group trained (and coordinate unit 1, unused without coordinate channels).
    """
    stored = load_torch_file(path)
    config, state = stored.get("config"), stored.get("state_dict")
    if isinstance(config, dict):
        config = {"object_coordinates": False, "trainable_layers": 5, "coordinate_unit_m": 1.0} | config
    if not isinstance(config, dict) or not isinstance(state, dict) or not all(k in config for k in ARCHITECTURE_KEYS):
        raise DataFileError(path, f"expected {{'config': dict with {list(ARCHITECTURE_KEYS)}, 'state_dict': dict}}")
    if expected_cfg is not None:
        differing = [
            f"{key} (file {config[key]!r}, config {getattr(expected_cfg, key)!r})"
            for key in ARCHITECTURE_KEYS
            if config[key] != getattr(expected_cfg, key)
        ]
        if differing:
            raise DataFileError(
                path, f"descriptor network was trained with another architecture: {', '.join(differing)}"
            )
    model = _network(config, pretrained=False)
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        raise DataFileError(path, f"weights do not fit the stored config ({error})") from None
    return model.eval()


def _check_rgb(rgb: Any, name: str) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        got = f"shape {rgb.shape}, dtype {rgb.dtype}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ValueError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {got}")


def rgb_to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 RGB to a (3, H, W) float32 tensor in [0, 1]."""
    _check_rgb(rgb, "rgb")
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255)


def compute_descriptors(model: DenseDescriptorNet, rgb: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, D) float32 descriptor image of one (H, W, 3) uint8 RGB image (any size).

    A network with ``crop_size`` > 0 needs the (H, W) bool ``mask`` of the object to describe: it
    runs on the crop of the mask's box and returns its descriptors at the image pixels of that box,
    NaN elsewhere (:mod:`shoepose.descriptors.crops`); all NaN for an empty mask. A whole-image
    network ignores ``mask``.
    """
    device = next(model.parameters()).device
    model.eval()
    box = None
    if model.crop_size:
        if mask is None:
            raise ValueError(f"mask: a network trained on {model.crop_size}-pixel object crops needs the object's mask")
        if mask.shape != rgb.shape[:2] or mask.dtype != bool:
            raise ValueError(
                f"mask: expected a {rgb.shape[:2]} bool array (the image's size), got {mask.shape} {mask.dtype}"
            )
        if not mask.any():
            return np.full(mask.shape + (model.head.out_channels,), np.nan, dtype=np.float32)
        box = mask_box(mask)
        _check_rgb(rgb, "rgb")
        network_input = crop_image(rgb, box, model.crop_size)
    else:
        network_input = rgb
    with torch.inference_mode():
        out = model(rgb_to_tensor(network_input).unsqueeze(0).to(device))[0]
    descriptors = out.permute(1, 2, 0).cpu().numpy().astype(np.float32)
    return descriptors if box is None else crop_to_image(descriptors, box, rgb.shape[:2])


def foreground_pixels(model: DenseDescriptorNet, descriptor_image: np.ndarray, min_distance_m: float) -> np.ndarray:
    """(H, W) bool: the pixels of ``descriptor_image`` (H, W, D), ``model``'s output, whose object
    coordinates (its coordinate channels times ``coordinate_unit_m``) lie at least ``min_distance_m``
    metres from ``BACKGROUND_COORDINATES_M``, the target of every background pixel in training; a
    NaN pixel (outside a crop network's box) is not one of them."""
    if not model.object_coordinates:
        raise ValueError(
            "foreground_pixels: the network has no object-coordinate channels (descriptors.object_coordinates "
            "= false); set registration.don.observation.foreground_distance_m to 0"
        )
    if descriptor_image.ndim != 3 or descriptor_image.shape[2] != model.head.out_channels:
        raise ValueError(
            f"descriptor_image: expected an (H, W, {model.head.out_channels}) image of this network, "
            f"got shape {descriptor_image.shape}"
        )
    coordinates_m = descriptor_image[..., -COORDINATE_CHANNELS:].astype(np.float64) * model.coordinate_unit_m
    return np.linalg.norm(coordinates_m - np.asarray(BACKGROUND_COORDINATES_M), axis=-1) >= min_distance_m
