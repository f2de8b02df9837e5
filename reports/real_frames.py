"""Render docs/real-frames.png: the AR.Drone 2.0 captures, decoded by the drone client's own video path and
sent over the wire at the drone's 640×360 as the drone client sends them, beside the depth `learned` reads
from them (the network at its training size, 160×90) and the network run at 640×360 itself (what
`learned` did before it read frames at its training size), with the windows the reward takes from each
(tests/integration/test_real_frames.py runs the same path).

    .venv/bin/python reports/real_frames.py [--out docs/real-frames.png] [--json reports/real-frames.json]
"""

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drone_client.pave import PaVEReader  # noqa: E402
from drone_client.video import H264Decoder, to_rgb  # noqa: E402
from protocol.codec import decode, encode  # noqa: E402
from protocol.messages import Observation  # noqa: E402
from server.depth.estimator import make_estimator  # noqa: E402
from server.depth.model import predict  # noqa: E402
from server.rl.method import reward_settings  # noqa: E402
from server.rl.reward import clearance, depth_values  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "drone_client" / "fixtures"
READINGS = ("learned", "network at 640x360")
SHOWN = (("pave.bin", 0), ("pave.bin", -1), ("pave-68.bin", -1))  # (capture, decoded picture)


def pictures(name: str) -> list[np.ndarray]:
    reader, decoder, out = PaVEReader(), H264Decoder(), []
    reader.feed((FIXTURES / name).read_bytes())
    for header, payload in reader.frames():
        out += [to_rgb(p, header) for p in decoder.decode(header, payload)]
    return out


def on_the_server(rgb: np.ndarray) -> np.ndarray:
    h, w = rgb.shape[:2]
    obs = Observation(vehicle="drone0", seq=1, cmd_seq=1, t_capture_ns=0, exec_ns=0, t_send_ns=0, width=w, height=h,
                      frame=rgb)
    return decode(*encode(obs), expect=Observation).frame


def box(ax, win, colour):
    rows, cols = win
    ax.add_patch(plt.Rectangle((cols.start, rows.start), cols.stop - cols.start, rows.stop - rows.start,
                               fill=False, edgecolor=colour, linewidth=1.5))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "real-frames.png"))
    p.add_argument("--json", default=str(ROOT / "reports" / "real-frames.json"))
    a = p.parse_args()
    est, settings = make_estimator("learned"), reward_settings("navren")
    fig, axes = plt.subplots(len(SHOWN), 1 + len(READINGS), figsize=(15, 2.9 * len(SHOWN)), squeeze=False)
    rows = []
    for (name, index), (ax_f, *ax_ds) in zip(SHOWN, axes):
        frame = on_the_server(pictures(name)[index])
        ax_f.imshow(frame)
        ax_f.set_title(f"{name}, picture {index}: as the server receives it (640x360)", fontsize=9)
        for reading, ax_d in zip(READINGS, ax_ds):
            d = est.estimate(frame) if reading == "learned" else predict(est.net, frame[None])[0]
            w = depth_values(d, settings)
            crash = clearance(w, settings) < settings.d_thresh
            rows.append({"capture": name, "picture": index, "reading": reading, "d_m": [w.d_l, w.d_c, w.d_r],
                         "virtual_crash": bool(crash), "depth_p5_m": float(np.percentile(d, 5)),
                         "depth_p95_m": float(np.percentile(d, 95))})
            im = ax_d.imshow(d, cmap="magma_r", vmin=0, vmax=5)
            for win, colour in ((w.left, "tab:blue"), (w.centre, "white"), (w.right, "tab:green")):
                box(ax_d, win, colour)
            label = "learned (read at 160x90)" if reading == "learned" else reading
            ax_d.set_title(f"{label}: d_l {w.d_l:.2f}  d_c {w.d_c:.2f}  d_r {w.d_r:.2f} m"
                           f"{'  (virtual crash)' if crash else ''}", fontsize=9)
            fig.colorbar(im, ax=ax_d, fraction=0.03, label="m")
        for ax in (ax_f, *ax_ds):
            ax.set_xticks([]), ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(a.out, dpi=64)
    Path(a.json).write_text(json.dumps({"estimator": "learned", "checkpoint": Path(est.checkpoint).name,
                                        "reward": "navren", "frames": rows}, indent=1) + "\n")
    for r in rows:
        dl, dc, dr = r["d_m"]
        print(f"{r['capture']:12s} {r['picture']:3d} {r['reading']:20s} d_l/d_c/d_r {dl:.2f} {dc:.2f} {dr:.2f} m"
              f"  crash {r['virtual_crash']}")
    print(f"wrote {a.out} and {a.json}")


if __name__ == "__main__":
    main()
