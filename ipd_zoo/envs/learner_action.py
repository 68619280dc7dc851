"""Which of the learner's actions is compared with the peers: the one rule every view calls.

In order of precedence:

1. the action given with the step (``step(..., deterministic_action=)``), or in
   ``paired_action`` mode the second half of the learner's action, which then admits no other;
2. one set before the step (``set_deterministic_action``, the way through wrappers), used once;
3. ``learner_policy(obs)`` called by the env on ``s_t``;
4. the executed action, with a one-time ``UserWarning`` when peers are present, unless
   ``learner_policy="executed"`` says it is on purpose.

The views (:mod:`~ipd_zoo.envs.parallel`, :mod:`~ipd_zoo.envs.vector`) check the executed
action and call :meth:`LearnerActionSource.compare`; it checks every other candidate itself.

With a metric that compares Gaussian policies (``w2``) the compared action is the learner's
Gaussian, ``[mean, std]`` (``2 A`` numbers, std > 0), through every one of these channels
(``paired_action``: ``[executed, mean, std]``, ``3 A``); the executed action, which has no
std, is never compared, so one of the first three is required.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable

import numpy as np

from .checks import check_box_action, check_gaussian, check_probabilities, one_hot

__all__ = ["EXECUTED", "LearnerActionSource"]

#: ``learner_policy=EXECUTED`` compares the executed action on purpose (no warning).
EXECUTED = "executed"

_PAIRED_ALONE = (
    "paired_action=True: the deterministic action is the second half of the learner's action; do not also use {what}"
)


class LearnerActionSource:
    """The learner's action to compare, for one view.

    :param learner_policy: ``None``, a callable ``obs -> deterministic action``, or ``"executed"``.
    :param num_peers: warn about the executed action only when there is someone to compare with.
    :param discrete: the task is Discrete: deterministic actions are probabilities.
    :param shape: the shape of one deterministic action the view compares, ``(A,)`` or ``(K, A)``.
    :param batched: the vector env's: ``(K, obs_dim) -> (K, A)`` and plural messages.
    :param paired: ``paired_action`` mode: the step's action carries the deterministic one.
    :param executed_as_index: the view passes a Discrete task's executed action as its index,
        one-hot encoded here when it is the one compared.
    :param gaussian: the metric compares Gaussian policies: ``shape`` is that of ``[mean, std]``
        (``2 A`` wide) and the std must be > 0.
    """

    def __init__(
        self,
        learner_policy: Callable[[np.ndarray], Any] | str | None,
        num_peers: int,
        *,
        discrete: bool,
        shape: tuple[int, ...],
        batched: bool,
        paired: bool = False,
        executed_as_index: bool = False,
        gaussian: bool = False,
    ):
        if paired and learner_policy is not None:
            raise ValueError(_PAIRED_ALONE.format(what="learner_policy"))
        self.num_peers = num_peers
        self.batched = batched
        self.paired = paired
        self._discrete = discrete
        self._gaussian = gaussian
        self._shape = shape
        #: the width of the executed action (the first part of a paired action)
        self._width = shape[-1] // 2 if gaussian else shape[-1]
        self._one_hot = shape[-1] if discrete and executed_as_index else None
        s = "s" if batched else ""
        if gaussian:  # the messages say what is expected: the learner's [mean, std]
            self._given = f"the learner's [mean, std] given as deterministic_action{s}="
            self._set = f"the learner's [mean, std] from set_deterministic_action{s}"
            self._from_policy = "the learner's [mean, std] from learner_policy"
            self._in_pair = "the learner's [mean, std] in its paired action [executed, mean, std]"
        else:
            self._given = f"deterministic_action{s}" if batched else "deterministic action"
            self._set = f"deterministic action{s}"
            self._from_policy = f"learner_policy's action{s}"
        #: the action set before the step (:meth:`set_pending`), checked; forgotten after the step
        self.pending: np.ndarray | None = None
        self._warned = False
        self.set_policy(learner_policy)

    def set_policy(self, learner_policy: Callable[[np.ndarray], Any] | str | None) -> None:
        """Set (or with ``None`` clear) the policy; ``"executed"`` compares the executed action on purpose.

        :raises TypeError: for anything else, naming what was given (an array is not a policy).
        :raises ValueError: a policy in ``paired_action`` mode, or a string other than ``"executed"``.
        """
        if self.paired and learner_policy is not None:
            raise ValueError(_PAIRED_ALONE.format(what="a learner_policy"))
        # isinstance first: comparing an array with a string is elementwise (an ambiguous truth value)
        if isinstance(learner_policy, str):
            if learner_policy != EXECUTED:
                raise ValueError(
                    f"learner_policy={learner_policy!r} is not a policy; the only string it takes is {EXECUTED!r}"
                )
            if self._gaussian:
                raise ValueError(_NO_STD.format(what="learner_policy='executed'"))
        elif learner_policy is not None and not callable(learner_policy):
            hint = (
                "; to compare a fixed action pass it as step(..., deterministic_action=...)"
                if isinstance(learner_policy, (np.ndarray, list, tuple)) or hasattr(learner_policy, "__array__")
                else ""
            )
            raise TypeError(
                f"learner_policy must be a callable obs -> deterministic action, 'executed' or None, "
                f"got {type(learner_policy).__name__}{hint}"
            )
        self.policy = learner_policy
        #: the function to call on ``s_t``, or ``None`` (decided here, not per step)
        self._call = learner_policy if callable(learner_policy) else None

    def set_pending(self, action: Any) -> None:
        """Compare ``action`` at the next step (checked now, then forgotten after that step)."""
        if self.paired:
            raise ValueError(_PAIRED_ALONE.format(what="set_deterministic_action"))
        self.pending = self._check(action, self._set)

    def compare(self, executed: np.ndarray, obs: np.ndarray, given: Any = None) -> np.ndarray:
        """The checked action the peers are compared with, by the precedence above.

        :param executed: the executed action, already checked by the view.
        :param obs: ``s_t`` as the policy takes it, ``(obs_dim,)`` or ``(K, obs_dim)``.
        :param given: the step's ``deterministic_action(s)=``, unchecked, or ``None``.
        """
        if given is not None:
            if self.paired:
                raise ValueError(_PAIRED_ALONE.format(what="deterministic_action="))
            return self._check(given, self._given)
        pending = self.pending
        if pending is not None:
            return pending
        call = self._call
        if call is not None:
            out = call(obs)
            if out is None or type(out) is tuple:  # rare: checked here, where the message can say why
                out = _only_the_action(out)
            return self._check(out, self._from_policy)
        if self._gaussian and self.num_peers:
            raise ValueError(_NO_STD.format(what="only the executed action"))
        if self.policy is None and self.num_peers and not self._warned:
            self._warned = True
            warnings.warn(
                "no deterministic action for the learner: the executed (noisy) action is compared with the "
                "peers, which inflates uniqueness. Pass learner_policy=fn (fn(obs) -> deterministic action), "
                "call env.unwrapped.set_learner_policy(fn) or set_deterministic_action(mu) before step, or "
                "learner_policy='executed' if comparing the executed action is what you want.",
                UserWarning,
                stacklevel=4,
            )
        return executed if self._one_hot is None else one_hot(executed, self._one_hot)

    def split_paired(self, both: np.ndarray, given: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """``paired_action`` mode: the checked ``[executed, deterministic]`` action as its two
        parts (with a Gaussian metric ``[executed, mean, std]``: the executed action and
        ``[mean, std]``, its std checked > 0).

        :param both: the learner's action, checked by the view as one ``(2 A,)`` (or ``(3 A,)``) array.
        :param given: the step's ``deterministic_action=``, which this mode refuses.
        """
        if given is not None:
            raise ValueError(_PAIRED_ALONE.format(what="deterministic_action="))
        width = self._width
        if self._gaussian:
            return both[:width], check_gaussian(both[width:], self._shape, self._in_pair)
        return both[:width], both[width:]

    def _check(self, action: Any, what: str) -> np.ndarray:
        if self._discrete:
            return check_probabilities(action, self._shape, what)
        if self._gaussian:
            return check_gaussian(action, self._shape, what)
        return check_box_action(action, self._shape, what)


_NO_STD = (
    "the metric compares the learner's Gaussian policy, but {what} was given: pass its [mean, std] as "
    "deterministic_action=, set_deterministic_action, a learner_policy returning it, or use paired_action=True "
    "with [executed, mean, std]"
)


def _only_the_action(out: tuple | None) -> tuple:
    """What a ``learner_policy`` returned when it is ``None`` or a tuple: a tuple of plain numbers
    is an action; anything else is refused, saying why (SB3's ``predict`` returns
    ``(action, state)``, which numpy would only report as a ragged array)."""
    if out is None:
        raise TypeError("learner_policy returned None; it must return the deterministic action for obs")
    if all(isinstance(x, (int, float, np.number)) and not isinstance(x, bool) for x in out):
        return out
    raise TypeError(
        f"learner_policy returned a tuple of {len(out)}; pass a function returning only the action, "
        "e.g. lambda obs: model.predict(obs, deterministic=True)[0]"
    )
