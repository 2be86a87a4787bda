"""A feature extractor that remembers what it extracted, so the benchmark can time the on-line learning alone.

``OnlineDetector.train`` runs the extractor itself before it trains (``online.py`` ``_make_frames``).
The issue asks for the time to add a class *with features already extracted*, so the benchmark wraps
the real extractor in :class:`CachedExtractor`, extracts every frame once (timed on its own), and then
``train``/``predict`` read the stored proposals and features back. Entries are keyed by the identity
of the image array (the detector passes the caller's arrays through unchanged), and a hit is only
accepted for the same mode and the same boxes, so a cached answer is always the real extractor's answer.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch
from tqdm import tqdm

__all__ = ["CachedExtractor"]


class CachedExtractor:
    """Memoising wrapper of an ``extractor_protocol.ProposalFeatures``.

    Args:
        inner: the real extractor (``feature_dim``, ``normalizer``, ``extract(images, mode, boxes)``).
        storage_dtype: dtype of the stored features. float16 is what ``OnlineDetector`` stores by default,
            so the detector keeps the very same tensors (``Tensor.to`` of the same dtype is a no-op) and the
            cache costs no memory of its own; 3150 frames x 500 proposals x 1024 features are 3.2 GB in float16.

    Attributes:
        hits, misses: lookups answered from the cache / by the inner extractor.
    """

    def __init__(self, inner, storage_dtype: torch.dtype = torch.float16) -> None:
        self.inner = inner
        self.feature_dim = int(inner.feature_dim)
        self.normalizer = inner.normalizer
        self.storage_dtype = storage_dtype
        # id(image) -> (image kept alive so its id is never reused, mode, boxes or None, proposals, features)
        self._store: dict[int, tuple[np.ndarray, str, torch.Tensor | None, torch.Tensor, torch.Tensor]] = {}
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._store)

    def _lookup(self, image: np.ndarray, mode: str,
                boxes: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor] | None:
        entry = self._store.get(id(image))
        if entry is None or entry[0] is not image or entry[1] != mode:
            return None
        cached_boxes = entry[2]
        if (boxes is None) != (cached_boxes is None):
            return None
        if (boxes is not None and cached_boxes is not None
                and not (boxes.shape == cached_boxes.shape and torch.equal(boxes.float(), cached_boxes))):
            return None
        return entry[3], entry[4]

    def _remember(self, images: Sequence[np.ndarray], mode: str, boxes: Sequence[torch.Tensor] | None,
                  outputs: list[tuple[torch.Tensor, torch.Tensor]]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        stored = []
        for i, (img, (props, feats)) in enumerate(zip(images, outputs)):
            b = None if boxes is None else boxes[i].detach().float().clone()
            entry = (img, mode, b, props.float().contiguous(), feats.to(self.storage_dtype).contiguous())
            self._store[id(img)] = entry
            stored.append((entry[3], entry[4]))
        return stored

    def extract(self, images: Sequence[np.ndarray], mode: str = "test",
                boxes: Sequence[torch.Tensor] | None = None) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """As the inner extractor; images already seen with the same mode and boxes are answered from the cache.

        Returns:
            per image (proposals float32 Tensor[R, 4] xyxy pixels, features Tensor[R, D] in ``storage_dtype``).
        """
        if boxes is not None and len(boxes) != len(images):
            raise ValueError(f"got {len(boxes)} box sets for {len(images)} images")
        found = [self._lookup(img, mode, None if boxes is None else boxes[i]) for i, img in enumerate(images)]
        missing = [i for i, f in enumerate(found) if f is None]
        self.hits += len(images) - len(missing)
        self.misses += len(missing)
        if missing:
            sub_images = [images[i] for i in missing]
            sub_boxes = None if boxes is None else [boxes[i] for i in missing]
            fresh = self.inner.extract(sub_images, mode=mode, boxes=sub_boxes)
            for i, out in zip(missing, self._remember(sub_images, mode, sub_boxes, fresh)):
                found[i] = out
        return found  # type: ignore[return-value]

    def precompute(self, images: Sequence[np.ndarray], mode: str, boxes: Sequence[torch.Tensor] | None = None,
                   batch_size: int = 8, desc: str = "extract") -> float:
        """Extract and store every image (batches of ``batch_size``, with a progress bar).

        Returns:
            wall-clock seconds spent in the inner extractor.
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        seconds = 0.0
        with tqdm(total=len(images), desc=desc, unit="frame", mininterval=2) as bar:
            for start in range(0, len(images), batch_size):
                chunk = list(images[start:start + batch_size])
                chunk_boxes = None if boxes is None else list(boxes[start:start + batch_size])
                t0 = time.perf_counter()
                out = self.inner.extract(chunk, mode=mode, boxes=chunk_boxes)
                seconds += time.perf_counter() - t0
                self._remember(chunk, mode, chunk_boxes, out)
                bar.update(len(chunk))
        return seconds
