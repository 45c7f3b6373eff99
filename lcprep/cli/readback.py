"""`python -m lcprep.cli.readback FILE...`: read exported MCAP files back (every CRC checked, every
message decoded) and print their summaries; a script's helper, not an `lcprep` command."""

from __future__ import annotations

import sys

from lcprep.mcap.readback import summary_text


def main(argv: list[str]) -> None:
    for arg in argv:
        print(summary_text(arg))


if __name__ == "__main__":
    main(sys.argv[1:])
