"""Complete one RGB-D frame and evaluate it: the Python twin of `cssc complete` + `cssc eval`.

    python complete_frame.py RGB.png DEPTH.png CAMERA.json [--label LABEL.png] [--gt GT.ply] [-o OUT.ply]

Without --label the segmentation net labels the input. Prints each step as it finishes.
"""

import argparse

import cssc


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rgb")
    p.add_argument("depth")
    p.add_argument("camera")
    p.add_argument("--label")
    p.add_argument("--gt", help="ground-truth PLY to evaluate against")
    p.add_argument("--config", default="tiny")
    p.add_argument("--max-views", type=int)
    p.add_argument("-o", "--out", default="completed.ply")
    a = p.parse_args()

    print(cssc.Device())
    camera = cssc.Camera.from_json(a.camera)
    rgb, depth = cssc.read_rgb(a.rgb), cssc.read_depth(a.depth)
    label = cssc.read_label(a.label) if a.label else None

    def step(s):
        print(f"step {s['step']}: view c{s['view'] + 1:02d}, +{s['points_added']} points, "
              f"Area {100 * s['area_ratio']:.1f}% of Area(P0)")

    cloud, report = cssc.complete(rgb, depth, camera, label, config=a.config,
                                  max_views=a.max_views, progress=step)
    cloud.to_ply(a.out)
    print(f"{report['input_points']} input points -> {len(cloud)} points in {a.out} "
          f"({report['stop_reason']})")
    if a.gt:
        before = cssc.evaluate(cssc.backproject(rgb, depth, camera, label), cssc.Cloud.from_ply(a.gt))
        after = cssc.evaluate(cloud, cssc.Cloud.from_ply(a.gt))
        print(f"CD (l1) {before['cd_l1']:.4f} -> {after['cd_l1']:.4f}")


if __name__ == "__main__":
    main()
