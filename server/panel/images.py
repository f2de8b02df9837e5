"""The camera frame as JPEG and the depth map as a PNG with the reward's three windows (Fig. 2)."""

import cv2
import numpy as np

from server.rl.reward import RewardSettings, depth_values

SCALE = 3  # sim frames are small (160x90): draw the depth map larger so the labels read


def frame_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    return buf.tobytes()


def depth_png(depth: np.ndarray, settings: RewardSettings) -> bytes:
    w = depth_values(depth, settings)
    cap = settings.depth_cap_m
    d = np.where(depth <= 0.0, cap, np.minimum(depth, cap))
    far = max(1.0, float(np.percentile(d, 98)))  # the frame's own range: indoors most depths are short
    near = (255 * (1.0 - np.minimum(d, far) / far)).astype(np.uint8)  # near is bright
    img = cv2.applyColorMap(near, cv2.COLORMAP_INFERNO)
    img = cv2.resize(img, (depth.shape[1] * SCALE, depth.shape[0] * SCALE), interpolation=cv2.INTER_NEAREST)
    colors = {"d_l": (255, 200, 0), "d_c": (0, 255, 0), "d_r": (0, 160, 255)}
    for (rows, cols), (name, color), metres in zip((w.left, w.centre, w.right), colors.items(), (w.d_l, w.d_c, w.d_r)):
        p0 = (cols.start * SCALE, rows.start * SCALE)
        p1 = (cols.stop * SCALE - 1, rows.stop * SCALE - 1)
        cv2.rectangle(img, p0, p1, color, 2)
        cv2.putText(img, f"{name} {metres:.2f}m", (p0[0] + 4, p0[1] + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1,
                    cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes()
