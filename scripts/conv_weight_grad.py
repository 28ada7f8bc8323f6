#!/usr/bin/env python3
"""Times the two ways of taking a 3x3 convolution's weight gradient in libtorch, per layer of the
Table 1 network at 30x30 with a minibatch of 256: burn's generic way (what burn-tch inherits: a
convolution of the input, batch and channels swapped, by the output gradient as the kernel) and
libtorch's own convolution backward. Usage: python3 scripts/conv_weight_grad.py [--threads N]"""
import argparse
import time

import torch


def ms(f, n=5):
    f()
    start = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - start) / n * 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=256)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    total = [0.0, 0.0]
    for side, cin, cout in [(30, 3, 32), (30, 32, 32), (15, 32, 64), (15, 64, 64), (8, 64, 128), (8, 128, 128)]:
        x = torch.randn(args.batch, cin, side, side)
        w = torch.randn(cout, cin, 3, 3)
        g = torch.randn(args.batch, cout, side, side)

        def generic():
            return torch.conv2d(x.transpose(0, 1), g.transpose(0, 1), padding=1).transpose(0, 1)

        def own():
            return torch.ops.aten.convolution_backward(
                g, x, w, None, [1, 1], [1, 1], [1, 1], False, [0, 0], 1, [False, True, False]
            )[1]

        assert torch.allclose(generic(), own(), rtol=1e-3, atol=0.1)
        a, b = ms(generic), ms(own)
        total[0] += a
        total[1] += b
        print(f"{side}x{side} {cin}->{cout}: generic {a:.1f} ms, libtorch's own {b:.1f} ms ({a / b:.2f}x)")
    print(f"six layers: generic {total[0]:.1f} ms, libtorch's own {total[1]:.1f} ms ({total[0] / total[1]:.2f}x)")


if __name__ == "__main__":
    main()
