"""The paper's SFT image augmentations (supplementary table), plain torch on uint8 frames.

Applied per frame, in the table's order, each with its own probability::

    brightness   factor 0.2, p 0.5   x * U(0.8, 1.2)
    saturation   factor 0.2, p 0.5   blend with grayscale by U(0.8, 1.2)
    posterize    4 bits,     p 0.5   keep the 4 high bits
    sharpness    factor 0.2, p 0.5   blend with a 3x3 smoothed image by U(0.8, 1.2)
    autocontrast             p 0.3   stretch each channel to 0..255
    gaussian blur            p 0.2   kernel 5, sigma U(0.1, 2.0)
    random masking           p 0.2   zero one rectangle of 2-33 % area, aspect 0.3-3.3

"factor f" is read as a random factor in ``[1 - f, 1 + f]`` (torchvision ``ColorJitter`` style);
the smoothing kernel, blur and masking ranges are torchvision's defaults. All randomness comes from
the given ``torch.Generator``, so a seed fixes the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F


def _uniform(g: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * float(torch.rand((), generator=g))


def _gray(x: torch.Tensor) -> torch.Tensor:
    return (0.299 * x[0] + 0.587 * x[1] + 0.114 * x[2]).unsqueeze(0)


def brightness(x: torch.Tensor, factor: float) -> torch.Tensor:
    return (x * factor).clamp(0, 255)


def saturation(x: torch.Tensor, factor: float) -> torch.Tensor:
    return (_gray(x) + factor * (x - _gray(x))).clamp(0, 255)


def posterize(x: torch.Tensor, bits: int) -> torch.Tensor:
    return (x.to(torch.uint8) & (0xFF << (8 - bits) & 0xFF)).float()


def sharpness(x: torch.Tensor, factor: float) -> torch.Tensor:
    kernel = torch.tensor([[1.0, 1.0, 1.0], [1.0, 5.0, 1.0], [1.0, 1.0, 1.0]]) / 13.0
    smooth = F.conv2d(x.unsqueeze(1), kernel.view(1, 1, 3, 3), padding=1).squeeze(1).round()
    smooth[:, [0, -1], :] = x[:, [0, -1], :]
    smooth[:, :, [0, -1]] = x[:, :, [0, -1]]
    return (smooth + factor * (x - smooth)).clamp(0, 255)


def autocontrast(x: torch.Tensor) -> torch.Tensor:
    low = x.amin(dim=(1, 2), keepdim=True)
    high = x.amax(dim=(1, 2), keepdim=True)
    scale = torch.where(high > low, 255.0 / (high - low).clamp(min=1e-6), torch.ones_like(high))
    shift = torch.where(high > low, low, torch.zeros_like(low))
    return ((x - shift) * scale).clamp(0, 255)


def gaussian_blur(x: torch.Tensor, kernel_size: int, sigma: float) -> torch.Tensor:
    r = torch.arange(kernel_size, dtype=torch.float32) - (kernel_size - 1) / 2
    k1 = torch.exp(-(r**2) / (2 * sigma**2))
    k1 = k1 / k1.sum()
    kernel = (k1[:, None] * k1[None, :]).view(1, 1, kernel_size, kernel_size)
    padded = F.pad(x.unsqueeze(1), [kernel_size // 2] * 4, mode="reflect")
    return F.conv2d(padded, kernel).squeeze(1)


def random_mask(x: torch.Tensor, g: torch.Generator, scale=(0.02, 0.33), ratio=(0.3, 3.3)) -> torch.Tensor:
    _, h, w = x.shape
    for _ in range(10):
        area = h * w * _uniform(g, *scale)
        aspect = math.exp(_uniform(g, math.log(ratio[0]), math.log(ratio[1])))
        mh, mw = int(round(math.sqrt(area * aspect))), int(round(math.sqrt(area / aspect)))
        if 0 < mh < h and 0 < mw < w:
            top = int(torch.randint(0, h - mh + 1, (), generator=g))
            left = int(torch.randint(0, w - mw + 1, (), generator=g))
            x = x.clone()
            x[:, top : top + mh, left : left + mw] = 0
            return x
    return x


@dataclass(frozen=True)
class PaperAugmentation:
    """Callable on uint8 ``[N, H, W, 3]`` frames (tensor or array) with a generator; same shape out."""

    brightness: float = 0.2
    p_brightness: float = 0.5
    saturation: float = 0.2
    p_saturation: float = 0.5
    posterize_bits: int = 4
    p_posterize: float = 0.5
    sharpness: float = 0.2
    p_sharpness: float = 0.5
    p_autocontrast: float = 0.3
    blur_kernel: int = 5
    blur_sigma: tuple[float, float] = (0.1, 2.0)
    p_blur: float = 0.2
    p_mask: float = 0.2

    def __call__(self, frames, generator: torch.Generator) -> torch.Tensor:
        frames = torch.as_tensor(frames)
        if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"augment: expected uint8 [N, H, W, 3] frames, got {frames.dtype} {tuple(frames.shape)}")
        return torch.stack([self._frame(f, generator) for f in frames]) if len(frames) else frames

    def _frame(self, frame: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        x = frame.permute(2, 0, 1).float()

        def hit(p: float) -> bool:
            return float(torch.rand((), generator=g)) < p

        if hit(self.p_brightness):
            x = brightness(x, _uniform(g, 1 - self.brightness, 1 + self.brightness))
        if hit(self.p_saturation):
            x = saturation(x, _uniform(g, 1 - self.saturation, 1 + self.saturation))
        if hit(self.p_posterize):
            x = posterize(x.round(), self.posterize_bits)
        if hit(self.p_sharpness):
            x = sharpness(x, _uniform(g, 1 - self.sharpness, 1 + self.sharpness))
        if hit(self.p_autocontrast):
            x = autocontrast(x)
        if hit(self.p_blur):
            x = gaussian_blur(x, self.blur_kernel, _uniform(g, *self.blur_sigma))
        if hit(self.p_mask):
            x = random_mask(x, g)
        return x.round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0)
