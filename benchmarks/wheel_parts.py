"""Rebalance the wheel part folders (``.whl/p1`` …, written by ../shared/tools/gpu-wheels.sh) so that each device
call, which carries one part plus the project's tree, stays under the transfer limit.

    python benchmarks/wheel_parts.py [--dir .whl] [--limit-mib 64] [--margin-mib 1.5] [--dry-run]

The tree is what a call sends besides the part: the tracked files and the untracked ones git does not ignore.
Where a part and the tree exceed the limit, whole wheels move to a part with room; where that is not enough,
the part's piece of a split wheel (``<wheel>.partNN``) is cut in two and the pieces are numbered again in join
order, so the last part's ``cat <wheel>.part*`` joins the same bytes. A piece that fits nowhere
starts a new folder, as does a whole wheel that fits in no part, and the ``LAST`` marker (the part that joins
and installs) moves to the folder staged last.
Prints the staging order: one device call per folder, in that order, each carrying only its folder.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

MIB = 1024 * 1024


def tree_bytes(root: Path) -> int:
    """Bytes of the tracked files plus the untracked files git does not ignore."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=root,
                            capture_output=True, check=True).stdout.split(b"\0")
    return sum((root / name.decode()).stat().st_size for name in listed if name and (root / name.decode()).is_file())


def folder_bytes(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.iterdir() if path.is_file())


def part_folders(whl: Path) -> list[Path]:
    """The part folders in staging order (p1, p2, …, by number), the one holding LAST at the end."""
    folders = sorted((p for p in whl.iterdir() if p.is_dir() and p.name[:1] == "p" and p.name[1:].isdigit()),
                     key=lambda p: int(p.name[1:]))
    return sorted(folders, key=lambda p: (p / "LAST").exists())


def rebalance(whl: Path, budget: int, dry_run: bool = False) -> list[tuple[Path, int]]:
    """Moves and cuts files until every part folder holds at most ``budget`` bytes; returns (folder, bytes)
    in staging order."""
    folders = part_folders(whl)
    if not folders:
        raise SystemExit(f"{whl}: no part folders p1, p2, … (run ../shared/tools/gpu-wheels.sh first)")
    sizes = {folder: folder_bytes(folder) for folder in folders}
    # Each split wheel's pieces in join order; cutting a tail inserts it right after its piece, and the
    # pieces are renamed <wheel>.part00, .part01, ... in that order at the end.
    order: dict[str, list[Path]] = {}
    for piece in sorted((p for f in folders for p in f.iterdir() if ".whl.part" in p.name), key=lambda p: p.name):
        order.setdefault(piece.name.split(".whl.part")[0], []).append(piece)

    def renamed(old: Path, new: Path):
        for pieces in order.values():
            if old in pieces:
                pieces[pieces.index(old)] = new

    def room(folder):
        return budget - sizes[folder]

    def move(path: Path, target: Path):
        size = path.stat().st_size
        sizes[path.parent] -= size
        sizes[target] += size
        renamed(path, target / path.name)
        if not dry_run:
            shutil.move(str(path), target / path.name)

    def new_folder() -> Path:
        target = whl / f"p{max(int(f.name[1:]) for f in folders) + 1}"
        if not dry_run:
            target.mkdir()
            shutil.copy(folders[-1] / "stage.sh", target / "stage.sh")
            if (folders[-1] / "LAST").exists():
                shutil.move(str(folders[-1] / "LAST"), target / "LAST")
        sizes[target] = 0 if dry_run else folder_bytes(target)
        folders.append(target)
        return target

    def with_room(need: int, source: Path) -> Path | None:
        fits = [t for t in folders if t is not source and room(t) >= need]
        return max(fits, key=room) if fits else None

    for folder in list(folders):
        while sizes[folder] > budget:
            excess = sizes[folder] - budget
            # Whole files first (wheels, or pieces of a split wheel: their names keep the join order), the
            # smallest one that removes the excess, else the largest one that fits somewhere.
            files = sorted((p for p in folder.iterdir() if ".whl" in p.name), key=lambda p: p.stat().st_size)
            placeable = [(f, with_room(f.stat().st_size, folder)) for f in files]
            placeable = [(f, t) for f, t in placeable if t is not None]
            enough = [(f, t) for f, t in placeable if f.stat().st_size >= excess]
            if enough or placeable:
                move(*(enough[0] if enough else placeable[-1]))
                continue
            pieces = sorted((p for p in folder.iterdir() if ".whl.part" in p.name), key=lambda p: -p.stat().st_size)
            if not pieces or pieces[0].stat().st_size <= excess:
                # No part has room and nothing can be cut: a whole wheel that removes the excess opens a new part.
                whole = [f for f in files if excess <= f.stat().st_size <= budget]
                if not whole:
                    raise SystemExit(f"{folder}: over the budget by {excess} bytes and nothing to move or cut")
                move(whole[0], new_folder())
                continue
            piece = pieces[0]
            target = with_room(excess, folder) or with_room(1, folder) or new_folder()
            cut = min(excess, room(target))  # the rest of the excess goes on the next round
            sizes[folder] -= cut
            sizes[target] += cut
            base = piece.name.split(".whl.part")[0]
            tail = target / f"{base}.whl.part{len(order[base]):02d}t"  # renamed in join order below
            order[base].insert(order[base].index(piece) + 1, tail)
            if not dry_run:
                data = piece.read_bytes()
                tail.write_bytes(data[len(data) - cut:])
                piece.write_bytes(data[: len(data) - cut])
    if not dry_run:
        for base, pieces in order.items():
            temporary = [p.rename(p.with_name(p.name + ".tmp")) for p in pieces]
            for k, path in enumerate(temporary):
                path.rename(path.with_name(f"{base}.whl.part{k:02d}"))
    return [(folder, sizes[folder]) for folder in part_folders(whl)] if not dry_run else list(sizes.items())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path(".whl"))
    parser.add_argument("--limit-mib", type=float, default=64.0, help="what one device call may carry")
    parser.add_argument("--margin-mib", type=float, default=1.5, help="room left for files added later")
    parser.add_argument("--dry-run", action="store_true")
    args = parser.parse_args(argv)
    root = Path(__file__).resolve().parent.parent
    tree = tree_bytes(root)
    budget = int((args.limit_mib - args.margin_mib) * MIB) - tree
    print(f"tree {tree / 1e6:.2f} MB; each part may hold {budget / 1e6:.2f} MB")
    for folder, size in rebalance(args.dir, budget, args.dry_run):
        last = "  (joins and installs: stage it last)" if (folder / "LAST").exists() else ""
        print(f"{folder}: {size / 1e6:.2f} MB{last}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
