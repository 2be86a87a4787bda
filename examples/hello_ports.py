"""Two ends of a port in one script: the smallest r1det program to copy from.

Start a router first (`r1det server`), then run `python examples/hello_ports.py`. In another terminal,
`r1det name list` shows the ports while it runs and `r1det read /hello/dets:o` prints what it sends.
"""
import time

import numpy as np

from r1det.bus import Detections, Image, Node


def main() -> None:
    with Node("hello") as node:
        images = node.out_port("/hello/img:o", Image)
        dets = node.out_port("/hello/dets:o", Detections)
        inbox = node.in_port("/hello/img:i", Image, connect=["/hello/img:o"])
        for i in range(50):
            frame = np.zeros((240, 320, 3), np.uint8)
            frame[100:140, 5 * i:5 * i + 40] = (255, 0, 0)
            images.write(Image.rgb(frame))
            got = inbox.read(timeout=1.0)
            if got is not None:
                cols = np.flatnonzero(got.data[120, :, 0])
                box = [cols[0], 100, cols[-1] + 1, 140] if cols.size else [0, 0, 0, 0]
                dets.write(Detections(image_seq=got.seq, boxes=[box], scores=[1.0], labels=["red"], classes=["red"]))
                print(f"frame {got.seq}: red box at x={box[0]}..{box[2]}")
            time.sleep(0.1)


if __name__ == "__main__":
    main()
