"""A tqdm progress bar that is a no-op when quiet (the training stages' bars)."""
from __future__ import annotations

__all__ = ["Progress"]


class Progress:
    def __init__(self, total: int, desc: str, quiet: bool, initial: int = 0):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, initial=initial, unit="ep", dynamic_ncols=True)

    def update(self, n: int, **postfix) -> None:
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix(postfix, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
