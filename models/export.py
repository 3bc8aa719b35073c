"""Export a PickNet checkpoint (or random weights) to ONNX, opset 17, with
the fixed input shape the Rust side reads from the model."""

import argparse

import torch

from net import DILATIONS, OUTPUTS, PickNet

INPUT_H, INPUT_W = 544, 680


def export(model, path, h=INPUT_H, w=INPUT_W):
    model.eval()
    dummy = torch.zeros(1, 1, h, w)
    torch.onnx.export(
        model, dummy, path, opset_version=17, input_names=["image"],
        output_names=["logits"], dynamo=False,
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", help="state_dict from train.py; random weights if absent")
    ap.add_argument("--out", required=True)
    ap.add_argument("--dilations", type=int, nargs="+", default=DILATIONS,
                    help="dilations of the 1/8 blocks, as the checkpoint was trained (net.py)")
    ap.add_argument("--height", type=int, default=INPUT_H)
    ap.add_argument("--width", type=int, default=INPUT_W)
    args = ap.parse_args()
    torch.manual_seed(0)
    model = PickNet(dilations=tuple(args.dilations))
    if args.checkpoint:
        model.load_state_dict(torch.load(args.checkpoint, map_location="cpu"))
    export(model, args.out, args.height, args.width)
    print(f"wrote {args.out} ({sum(p.numel() for p in model.parameters())} params, outputs {OUTPUTS})")


if __name__ == "__main__":
    main()
