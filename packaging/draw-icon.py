#!/usr/bin/env python3
"""Rasterises sagitta.svg's shapes into sagitta.png (256 px, RGBA) with the standard library
only (the build machine has no SVG renderer): 4x4 supersampling, straight-alpha PNG."""
import math
import struct
import zlib

SIZE, SS = 256, 4


def hexrgb(h):
    return tuple(int(h[i:i + 2], 16) for i in (1, 3, 5))


def in_round_rect(x, y, x0, y0, w, h, r):
    cx = min(max(x, x0 + r), x0 + w - r)
    cy = min(max(y, y0 + r), y0 + h - r)
    return (x - cx) ** 2 + (y - cy) ** 2 <= r * r and x0 <= x <= x0 + w and y0 <= y <= y0 + h


def near_segment(x, y, a, b, half):
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
    px, py = ax + t * dx, ay + t * dy
    return (x - px) ** 2 + (y - py) ** 2 <= half * half


def in_wedge(x, y, c, r, a0, a1):
    dx, dy = x - c[0], y - c[1]
    if dx * dx + dy * dy > r * r:
        return False
    a = math.atan2(dy, dx)
    return a0 <= a <= a1


# Shapes in painting order: (test, rgb, opacity), as in sagitta.svg.
BLUE, WHITE, GOLD, RED = hexrgb("#1f4e79"), hexrgb("#ffffff"), hexrgb("#f2c14e"), hexrgb("#e4572e")
knee = (128, 128)
# The wedge from the thigh's extension (straight down, +90 deg) to the shank (towards (98, 180)).
shank_angle = math.atan2(180 - 128, 98 - 128)
shapes = [
    (lambda x, y: in_round_rect(x, y, 8, 8, 240, 240, 44), BLUE, 1.0),
    (lambda x, y: in_wedge(x, y, knee, 60, math.pi / 2, shank_angle), GOLD, 0.9),
    (lambda x, y: near_segment(x, y, (128, 40), (128, 128), 9), WHITE, 1.0),
    (lambda x, y: near_segment(x, y, (128, 128), (84, 204), 9), WHITE, 1.0),
    (lambda x, y: near_segment(x, y, (70, 212), (132, 218), 9), WHITE, 1.0),
    (lambda x, y: (x - 128) ** 2 + (y - 40) ** 2 <= 144, RED, 1.0),
    (lambda x, y: (x - 128) ** 2 + (y - 128) ** 2 <= 144, RED, 1.0),
    (lambda x, y: (x - 84) ** 2 + (y - 204) ** 2 <= 144, RED, 1.0),
]

rows = []
for py in range(SIZE):
    row = bytearray([0])
    for px in range(SIZE):
        acc = [0.0, 0.0, 0.0, 0.0]  # premultiplied
        for sy in range(SS):
            for sx in range(SS):
                x, y = px + (sx + 0.5) / SS, py + (sy + 0.5) / SS
                r = g = b = a = 0.0
                for test, rgb, op in shapes:
                    if test(x, y):
                        r = rgb[0] * op + r * (1 - op)
                        g = rgb[1] * op + g * (1 - op)
                        b = rgb[2] * op + b * (1 - op)
                        a = op + a * (1 - op)
                acc[0] += r
                acc[1] += g
                acc[2] += b
                acc[3] += a
        n = SS * SS
        alpha = acc[3] / n
        if alpha > 0:
            row += bytes(int(round(min(255, c / n / alpha))) for c in acc[:3])
        else:
            row += b"\0\0\0"
        row.append(int(round(alpha * 255)))
    rows.append(bytes(row))


def chunk(kind, data):
    body = kind + data
    return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)


png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", SIZE, SIZE, 8, 6, 0, 0, 0))
png += chunk(b"IDAT", zlib.compress(b"".join(rows), 9)) + chunk(b"IEND", b"")
with open(__file__.rsplit("/", 1)[0] + "/sagitta.png" if "/" in __file__ else "sagitta.png", "wb") as f:
    f.write(png)
