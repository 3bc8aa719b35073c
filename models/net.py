"""The segmentation network: a small depthwise-separable encoder-decoder
shaped for tract on one CPU core (see README.md, "Design").

Input: 1x1xHxW grayscale in [0, 1] (the region of interest scaled to the
model's fixed size). Output: 1x2x(H/2)x(W/2) logits:
  channel 0 "face": the pixel lies on a workpiece's visible top face;
  channel 1 "core": the pixel lies in the eroded centre of a top face.
Cores of touching faces never touch, so connected cores are the instance
seeds and the face mask is grown from them (segment.rs).
"""

import torch
from torch import nn

OUTPUTS = ("face", "core")
# Dilations of the 1/8 blocks after the stride-2 one, as the committed model
# (train.py and export.py --dilations; README.md, Design, for what more costs).
DILATIONS = (1, 2, 1)


def sep(cin, cout, stride=1, dilation=1):
    """Depthwise 3x3 then pointwise 1x1, one ReLU: the cheap block in tract."""
    return nn.Sequential(
        nn.Conv2d(cin, cin, 3, stride, dilation, dilation=dilation, groups=cin, bias=False),
        nn.Conv2d(cin, cout, 1),
        nn.ReLU(inplace=True),
    )


class Up(nn.Module):
    """1x1 to the skip's width at low resolution, nearest x2, add the skip."""

    def __init__(self, cin, cout):
        super().__init__()
        self.proj = nn.Conv2d(cin, cout, 1)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")

    def forward(self, x, skip):
        return self.up(self.proj(x)) + skip


class PickNet(nn.Module):
    def __init__(self, c1=16, c2=32, c3=64, dilations=DILATIONS):
        super().__init__()
        # Few input channels make the full-resolution stem cheap in tract.
        self.stem = nn.Sequential(nn.Conv2d(1, c1, 3, 2, 1), nn.ReLU(inplace=True))
        self.enc2 = nn.Sequential(sep(c1, c2, 2), sep(c2, c2))
        # At 1/8 a dilated block widens the receptive field past a 10 mm
        # face (about 40 input px) so that the core lands in its centre. A
        # dilation of 4 costs tract no more than 2; more width does (Design).
        self.enc3 = nn.Sequential(sep(c2, c3, 2), *[sep(c3, c3, dilation=d) for d in dilations])
        self.up3 = Up(c3, c2)
        self.dec2 = sep(c2, c2)
        self.up2 = Up(c2, c1)
        # No block at 1/2 resolution: each full pass there costs tract more
        # than the whole 1/8 stage.
        self.head = nn.Conv2d(c1, len(OUTPUTS), 1)

    def forward(self, x):
        s1 = self.stem(x)  # 1/2
        s2 = self.enc2(s1)  # 1/4
        s3 = self.enc3(s2)  # 1/8
        d2 = self.dec2(self.up3(s3, s2))
        return self.head(self.up2(d2, s1))
