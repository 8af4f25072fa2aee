"""The demo's story, measured: ``python -m benchmarks.demo_story [--out FOLDER]``.

Runs (or resumes, in ``--out``) ``swarmguard experiment countermeasure --detector default`` on
the ``sim`` preset with seed 0, finds the scenes in which each antagonist type won its ROI
without the countermeasure and lost it with it, writes them to the file that ships with the
package (``src/swarmguard/pretrained/demo-story.json``, read by ``swarmguard demo``) and prints,
per type, ``demo_story_<type>`` (that share), ``won_without_<type>`` and ``won_with_<type>``.
Expect about 5 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from swarmguard.experiments.demo_story import measure_demo_story, save_demo_story


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/demo-story"))
    arguments = parser.parse_args()
    started = time.perf_counter()
    story = measure_demo_story(arguments.out)
    path = save_demo_story(story)
    for kind, told in story.kinds.items():
        print(f"demo_story_{kind}: {told.story:.3f} share")
        print(f"won_without_{kind}: {told.won_without:.3f} share")
        print(f"won_with_{kind}: {told.won_with:.3f} share")
    print(f"demo_story_seconds: {time.perf_counter() - started:.0f} s")
    print(f"written: {path}")


if __name__ == "__main__":
    main()
