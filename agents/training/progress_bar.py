"""A progress bar per member, or nothing when progress is off."""

from __future__ import annotations

from typing import Any

__all__ = ["progress_bar"]


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(enabled: bool, **kwargs: Any):
    """A tqdm bar counting env-steps (``kwargs`` go to tqdm), or a silent stand-in.

    :param enabled: show the bar.
    """
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(unit="step", unit_scale=True, dynamic_ncols=True, **kwargs)
