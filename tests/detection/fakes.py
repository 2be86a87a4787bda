"""Test stand-ins for the detection tests: a small real feature extractor and synthetic images.

``PatchExtractor`` stands in for the off-line stage: its proposals are boxes jittered around the
saturated colour patches drawn on grey synthetic images plus random boxes, and its features are a
fixed random convolution of the image pooled with torchvision's ``roi_align``. ``draw`` makes the
images: grey noise of ``SIZE`` x ``SIZE`` pixels with one rectangle per named colour.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torchvision.ops import box_iou, roi_align

from r1det.detection.offline.normalization import FeatureNormalizer
from r1det.detection.online.config import FalkonConfig, MinibootstrapConfig, OnlineDetectorConfig

COLOURS = {"red": (220, 30, 30), "blue": (30, 40, 220), "green": (30, 200, 40)}
SIZE = 96


class PatchExtractor(torch.nn.Module):
    """Test fixture implementing ProposalFeatures (see module docstring)."""

    def __init__(self, pooled: int = 3, channels: int = 8, with_boxes_arg: bool = True) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(0)
        self.conv = torch.nn.Conv2d(3, channels, 3, padding=1)
        with torch.no_grad():
            self.conv.weight.copy_(torch.randn(self.conv.weight.shape, generator=gen))
            self.conv.bias.copy_(torch.randn(channels, generator=gen))
        self.pooled = pooled
        self.feature_dim = channels * pooled * pooled
        self.normalizer: FeatureNormalizer | None = None
        self.calls = 0
        if not with_boxes_arg:  # an extractor that predates the protocol's `boxes` argument
            self.extract = self._extract_no_boxes  # type: ignore[method-assign]

    def proposals(self, image: np.ndarray, n_random: int) -> torch.Tensor:
        rng = np.random.default_rng(int(image[::7, ::7].sum()) % (2**32))
        sat = image.max(axis=2).astype(int) - image.min(axis=2).astype(int)
        n, _, stats, _ = cv2.connectedComponentsWithStats((sat > 100).astype(np.uint8))
        boxes = []
        for x, y, w, h, area in stats[1:n]:
            if area < 20:
                continue
            base = np.array([x, y, x + w, y + h], dtype=np.float32)
            for _ in range(25):
                boxes.append(base + rng.normal(0, 0.15 * max(w, h), 4))
        xy = rng.uniform(0, SIZE - 20, (n_random, 2))
        wh = rng.uniform(10, 40, (n_random, 2))
        boxes += list(np.concatenate([xy, xy + wh], 1))
        b = torch.tensor(np.array(boxes, dtype=np.float32)).reshape(-1, 4)
        b[:, 0::2] = b[:, 0::2].clamp(0, image.shape[1])
        b[:, 1::2] = b[:, 1::2].clamp(0, image.shape[0])
        return b[(b[:, 2] - b[:, 0] > 2) & (b[:, 3] - b[:, 1] > 2)]

    @torch.no_grad()
    def extract(self, images, mode="test", boxes=None):
        self.calls += 1
        out = []
        for i, image in enumerate(images):
            props = self.proposals(image, 40 if mode == "train" else 30)
            if boxes is not None:
                props = torch.cat([boxes[i].float(), props])
            fmap = torch.relu(self.conv(torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255))
            feats = roi_align(fmap, [props], self.pooled, spatial_scale=1.0, sampling_ratio=2, aligned=True)
            out.append((props, feats.flatten(1)))
        return out

    def _extract_no_boxes(self, images, mode="test"):
        return PatchExtractor.extract(self, images, mode)


def draw(colour: str | None, rng: np.random.Generator, others: tuple[str, ...] = ()):
    """Grey noisy image with one patch of the colour (and patches of others); returns image and boxes."""
    img = np.clip(rng.normal(110, 12, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)
    boxes = {}
    taken = []
    for name in ([colour] if colour else []) + list(others):
        for _ in range(50):
            w, h = rng.integers(16, 30, 2)
            x, y = rng.integers(0, SIZE - w), rng.integers(0, SIZE - h)
            box = np.array([x, y, x + w, y + h], dtype=np.float32)
            if all(box_iou(torch.from_numpy(box[None]), torch.from_numpy(t[None]))[0, 0] == 0 for t in taken):
                break
        taken.append(box)
        img[y : y + h, x : x + w] = COLOURS[name]
        boxes[name] = box
    return img, boxes


def frames(colour: str, n: int, seed: int):
    rng = np.random.default_rng(seed)
    return [(img, b[colour]) for img, b in (draw(colour, rng) for _ in range(n))]


def fitted_extractor() -> PatchExtractor:
    """A PatchExtractor whose feature normaliser is fitted on four images (red, blue, green, none)."""
    ext = PatchExtractor()
    rng = np.random.default_rng(123)
    imgs = [draw(c, rng)[0] for c in ("red", "blue", "green", None)]
    ext.normalizer = FeatureNormalizer().fit(torch.cat([f for _, f in ext.extract(imgs, "train")]))
    return ext


#: a small, fast on-line detector configuration for these images
CONFIG = OnlineDetectorConfig(
    minibootstrap=MinibootstrapConfig(n_batches=3, batch_size=150, falkon=FalkonConfig(n_centres=200, max_iter=60)),
    refine_extra_batches=1,
)
