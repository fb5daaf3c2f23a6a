"""Rebuild docs/img/sim_vs_real.png: simulated frames beside real ones.

Real frames: ../shared/data/li2018-slip-sample (not part of the repo) and, when a `taxim`
install is given with --taxim, its shipped GelSight calibration frames. Run from the repo
root:  .venv/bin/python docs/img/make_sim_vs_real.py [--taxim SITE-PACKAGES/taxim]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2
import numpy as np

from vtlog.sim import synthesize

TILE = (256, 192)
REPO = Path(__file__).resolve().parents[2]
REAL = REPO.parent / "shared" / "data" / "li2018-slip-sample"


def tile(image: np.ndarray, caption: str) -> np.ndarray:
    out = cv2.resize(image, TILE, interpolation=cv2.INTER_AREA)
    cv2.rectangle(out, (0, 0), (TILE[0], 18), (0, 0, 0), -1)
    cv2.putText(out, caption, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def li_row(folder: Path, key: int, who: str) -> list[np.ndarray]:
    def frame(stream: str, index: int) -> np.ndarray:
        return cv2.imread(str(next(folder.glob(f"{stream}_imgw*{index:08d}.jpg"))))

    return [
        tile(frame("external", key), f"{who} Li camera"),
        tile(frame("gelsight", key), f"{who} Li GelSight key"),
        tile(frame("gelsight", key + 15), f"{who} Li GelSight key+15"),
        tile(frame("gelsight_lab", key), f"{who} Li GelSight Lab"),
    ]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--taxim", type=Path, help="path of an installed taxim package (to show its frames)")
    args = parser.parse_args()
    rows: list[list[np.ndarray]] = []
    rows.append(li_row(REAL / "object001" / "067_00_mm", 5076, "real"))
    with tempfile.TemporaryDirectory() as tmp:
        slip = Path(tmp) / "slip"
        synthesize("slip", slip, episodes=4, classes=["bottle", "can"], seed=2, progress=False)
        dat = (slip / "object001_result.dat").read_text().split("\n")[-1].split(" ")
        rows.append(li_row(slip / "object001" / f"{dat[6]}_mm", int(dat[5]), "sim"))
        fruit = Path(tmp) / "fruit"
        synthesize(
            "fruit", fruit, episodes=4, classes=["apple", "orange", "banana", "kiwi"], seed=1, progress=False
        )
        for name in ("apple", "orange"):
            base = fruit / name / "sample_0000"
            rows.append(
                [
                    tile(cv2.imread(str(base / "Grasping/RealSense/frame_0000.png")), f"sim {name} pinch 0"),
                    tile(cv2.imread(str(base / "Grasping/RealSense/frame_0029.png")), f"sim {name} pinch 29"),
                    tile(
                        cv2.imread(str(base / "Grasping/Gelsight/frame_0029.png")),
                        f"sim {name} GelSight pinch",
                    ),
                    tile(
                        cv2.imread(str(base / "Sliding/Gelsight/frame_0029.png")),
                        f"sim {name} GelSight slide",
                    ),
                ]
            )
        extra = [
            tile(
                cv2.imread(str(fruit / n / "sample_0000/Grasping/Gelsight/frame_0029.png")),
                f"sim {n} GelSight",
            )
            for n in ("banana", "kiwi")
        ]
    if args.taxim is not None:
        pack = np.load(args.taxim / "calib" / "gelsight" / "dataPack.npz", allow_pickle=False)
        mini = np.load(args.taxim / "calib" / "gelsight_mini" / "dataPack.npz", allow_pickle=False)
        rows.append(
            [
                tile(cv2.cvtColor(pack["imgs"][10], cv2.COLOR_RGB2BGR), "real taxim GelSight press"),
                tile(cv2.cvtColor(mini["imgs"][5], cv2.COLOR_RGB2BGR), "real taxim GelSight Mini"),
                *extra,
            ]
        )
    grid = np.concatenate([np.concatenate(r, axis=1) for r in rows], axis=0)
    out = REPO / "docs" / "img" / "sim_vs_real.png"
    cv2.imwrite(str(out), grid)
    print(f"wrote {out} ({grid.shape[1]}x{grid.shape[0]})")


if __name__ == "__main__":
    main()
