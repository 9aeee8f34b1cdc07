"""The losses on action-labelled transitions and planned paths, as TorchRL ``LossModule`` subclasses: the
inverse model, the latent model and GRED (paper 2.4-2.5). Conventions (keys, validation, ``reduction``) as in
:mod:`uvpn_rl.objectives.losses`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from uvpn_rl.modules.networks import LatentModel, PairHead, check_same_shape
from uvpn_rl.objectives._checks import check_actions, check_reduction, get_key, reduce
from uvpn_rl.objectives.losses import _rows, _UVPNLossBase

__all__ = ["InverseModelLoss", "LatentModelLoss", "GREDLoss"]


# --------------------------------------------------------------------------------------------------------------
class _TransitionLoss(_UVPNLossBase):
    """A loss on action-labelled transitions ``(o, a, o')``: their keys and the checked read of them."""

    @dataclass
    class _AcceptedKeys:
        """Keys read by the transition losses (:class:`InverseModelLoss`, :class:`LatentModelLoss`).

        Attributes:
            observation (NestedKey): o. Defaults to ``"observation"``.
            action (NestedKey): action taken. Defaults to ``"action"``.
            next_observation (NestedKey): o'. Defaults to ``("next", "observation")``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    num_actions: int

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.action, k.next_observation]

    def _transitions(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(o, a, o')`` read from ``tensordict``, shapes and actions checked (errors name the key)."""
        k, name = self.tensor_keys, type(self).__name__
        obs = get_key(tensordict, k.observation, name)
        nxt = get_key(tensordict, k.next_observation, name)
        check_same_shape(obs, nxt, str(k.observation), str(k.next_observation))
        action = get_key(tensordict, k.action, name)
        check_actions(action, self.num_actions, tensordict.batch_size, str(k.action))
        return obs, action, nxt


class InverseModelLoss(_TransitionLoss):
    """Cross-entropy of the inverse model ``l_inv(o, o')`` against the action taken.

    Updates: the inverse model only. Reads ``observation``, ``action`` (int64 ``[*B]``) and ``next_observation``.
    Out: ``loss_inverse`` and the diagnostic ``accuracy``. ``reduction="none"``: ``loss_inverse`` is ``[*B]``.
    """

    out_keys = ["loss_inverse", "accuracy"]
    inverse_model: PairHead
    inverse_model_params: TensorDictParams
    target_inverse_model_params: TensorDictParams

    def __init__(self, inverse_model: PairHead, *, reduction: str = "mean"):
        super().__init__()
        self.num_actions = inverse_model.num_actions
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(inverse_model, "inverse_model")

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs, action, nxt = self._transitions(tensordict)
        with self.inverse_model_params.to_module(self.inverse_model):
            logits = self.inverse_model.scores(obs, nxt)
        ce = F.cross_entropy(logits.reshape(-1, self.num_actions), action.reshape(-1), reduction="none")
        return TensorDict(loss_inverse=reduce(_rows(ce, action.shape, self.reduction), self.reduction),
                          accuracy=(logits.detach().argmax(-1) == action).float().mean())


# --------------------------------------------------------------------------------------------------------------
class LatentModelLoss(_TransitionLoss):
    """Squared error of a :class:`~uvpn_rl.modules.LatentModel`'s prediction for the action taken against the
    value's embedding of the next observation: ``||z(o) + delta(z(o))[a] - z(o')||^2``.

    Updates: the model's ``delta`` only (``z`` is detached: V is trained by its own loss). Reads ``observation``,
    ``action`` (int64 ``[*B]``) and ``next_observation``. Out: ``loss_model`` and the diagnostics ``error`` (mean
    ``||prediction - z(o')||``) and ``error_no_move`` (mean ``||z(o) - z(o')||``, the error of predicting no
    change: the model has learned something where ``error`` is below it). ``reduction="none"``: ``loss_model`` is
    ``[*B]``.
    """

    out_keys = ["loss_model", "error", "error_no_move"]
    latent_model: LatentModel
    latent_model_params: TensorDictParams
    target_latent_model_params: TensorDictParams

    def __init__(self, latent_model: LatentModel, *, reduction: str = "mean"):
        super().__init__()
        if not isinstance(latent_model, LatentModel):
            raise TypeError(f"LatentModelLoss needs a LatentModel, got {type(latent_model).__name__}")
        self.num_actions = latent_model.num_actions
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(latent_model, "latent_model")

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs, action, nxt = self._transitions(tensordict)
        with self.latent_model_params.to_module(self.latent_model):
            m = self.latent_model
            z, z_next = m.embed(torch.stack([obs, nxt]))  # one encoder call, detached and checked
            pred = m.predict_from_embeddings(z)
            pred = pred.gather(-2, action[..., None, None].expand(*action.shape, 1, m.latent_dim)).squeeze(-2)
        sq = (pred - z_next).pow(2).sum(-1)
        return TensorDict(loss_model=reduce(_rows(sq, action.shape, self.reduction), self.reduction),
                          error=(pred.detach() - z_next).norm(dim=-1).mean(),
                          error_no_move=(z - z_next).norm(dim=-1).mean())


# --------------------------------------------------------------------------------------------------------------
class GREDLoss(_UVPNLossBase):
    """Goal-relabelled expert distillation (paper 2.5, 6.6, Algorithm 1).

    Input: a batch of planned paths ``tau = (o_s, o_1, ..., o_g)``: ``path_observations`` ``[B, L, *obs]`` and
    ``path_mask`` bool ``[B, L]`` (True on the valid prefix; each path needs >= 2 valid vertices; the last valid
    vertex is the goal ``o_g``). The inverse model ``l_inv`` proposes actions; the goal policy ``l(o, g)`` is
    distilled from them with a KL term, ``loss_gred = KL(softmax(l_inv / teacher_temperature) || softmax(l))``
    (``kl_direction="forward"``: teacher first, i.e. cross-entropy with soft labels; ``"reverse"`` swaps them).

    * ``relabel="forward"``: one proposal ``l_inv(o_s, o_1)`` per path, student ``l(o_s, o_j)`` for goals ``o_j``
      taken every ``goal_stride`` (k) steps along tau, plus the final goal.
    * ``relabel="backward"``: every ``(o_t, o_t+1)`` on tau with the far goal kept: student ``l(o_t, o_g)`` against
      ``l_inv(o_t, o_t+1)``.
    * ``relabel="all"``: both at once: every ``(o_t, o_t+1)`` toward every later vertex ``o_j`` (``j > t``, every
      ``goal_stride`` steps, and ``o_g``): student ``l(o_t, o_j)`` against ``l_inv(o_t, o_t+1)``, since every part
      of a shortest path is a shortest path; about ``L^2 / 2`` pairs from a path of ``L`` vertices instead of ``L``,
      near goals among them, for the head's MLP alone (each vertex is still encoded once).

    The teacher is detached: ``loss_gred`` updates the goal policy only. With ``train_inverse=True`` the loss adds
    ``loss_inverse`` (Algorithm 1's ``L_Inv``: cross-entropy of ``l_inv`` on action-labelled transitions read from
    ``observation``/``action``/``next_observation`` of the same tensordict), which updates the inverse model only.
    Diagnostics: ``agreement`` (student argmax == teacher argmax), ``num_pairs``, and ``inverse_accuracy``.

    ``reduction="none"``: ``loss_gred`` is ``[num_pairs]``, one KL per (student, teacher) pair of the relabelling
    (path-major order: path ``b``'s pairs, then path ``b + 1``'s), not per path; ``loss_inverse`` is the batch
    shape of ``action``.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`GREDLoss`.

        Attributes:
            path_observations (NestedKey): planned paths ``[B, L, *obs]``. Defaults to ``"path_observations"``.
            path_mask (NestedKey): bool ``[B, L]`` valid-prefix mask. Defaults to ``"path_mask"``.
            observation (NestedKey): transitions for ``train_inverse``. Defaults to ``"observation"``.
            action (NestedKey): actions for ``train_inverse``. Defaults to ``"action"``.
            next_observation (NestedKey): successors for ``train_inverse``. Defaults to ``("next", "observation")``.
        """

        path_observations: NestedKey = "path_observations"
        path_mask: NestedKey = "path_mask"
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    goal_policy: PairHead
    goal_policy_params: TensorDictParams
    target_goal_policy_params: TensorDictParams
    inverse_model: PairHead
    inverse_model_params: TensorDictParams
    target_inverse_model_params: TensorDictParams

    RELABEL = ("forward", "backward", "all")

    def __init__(self, goal_policy: PairHead, inverse_model: PairHead, *, relabel: str = "backward",
                 goal_stride: int = 1, kl_direction: str = "forward", teacher_temperature: float = 1.0,
                 train_inverse: bool = False, inverse_coef: float = 1.0, reduction: str = "mean"):
        super().__init__()
        if relabel not in self.RELABEL:
            raise ValueError(f"unknown relabel {relabel!r}; expected one of {self.RELABEL}")
        if int(goal_stride) < 1:
            raise ValueError(f"goal_stride must be >= 1, got {goal_stride}")
        if kl_direction not in ("forward", "reverse"):
            raise ValueError(f"kl_direction must be 'forward' or 'reverse', got {kl_direction!r}")
        if not teacher_temperature > 0:
            raise ValueError(f"teacher_temperature must be > 0, got {teacher_temperature}")
        if goal_policy.num_actions != inverse_model.num_actions:
            raise ValueError(f"goal_policy has {goal_policy.num_actions} actions but inverse_model has "
                             f"{inverse_model.num_actions}")
        self.relabel, self.goal_stride, self.kl_direction = relabel, int(goal_stride), kl_direction
        self.teacher_temperature = float(teacher_temperature)
        self.train_inverse, self.inverse_coef = bool(train_inverse), float(inverse_coef)
        self.num_actions = goal_policy.num_actions
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(goal_policy, "goal_policy")
        self.convert_to_functional(inverse_model, "inverse_model")

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = [k.path_observations, k.path_mask]
        return keys + ([k.observation, k.action, k.next_observation] if self.train_inverse else [])

    @property
    def out_keys(self):
        return ["loss_gred"] + (["loss_inverse", "inverse_accuracy"] if self.train_inverse else []) + [
            "agreement", "num_pairs"]

    def _paths(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        k = self.tensor_keys
        path = get_key(tensordict, k.path_observations, "GREDLoss")
        mask = get_key(tensordict, k.path_mask, "GREDLoss")
        if mask.dtype != torch.bool or mask.dim() != 2:
            raise ValueError(f"{k.path_mask} must be a bool [B, L] tensor, got dtype {mask.dtype}, shape "
                             f"{tuple(mask.shape)}")
        if path.dim() < 3 or path.shape[:2] != mask.shape:
            raise ValueError(f"{k.path_observations} has shape {tuple(path.shape)}; expected [B, L, *obs] with "
                             f"[B, L] = {tuple(mask.shape)} from {k.path_mask}")
        lengths = mask.sum(1)
        if (lengths < 2).any():
            raise ValueError(f"every path needs >= 2 valid vertices; {k.path_mask} gives lengths {lengths.tolist()}")
        prefix = torch.arange(mask.shape[1], device=mask.device).unsqueeze(0) < lengths.unsqueeze(1)
        if not torch.equal(prefix, mask):
            raise ValueError(f"{k.path_mask} must be True on a prefix of each path (then False)")
        return path, mask, lengths

    def _pair_rows(self, mask, lengths):
        """``(student_obs, student_goal, teacher_obs, teacher_next)`` of the chosen relabelling scheme as rows of
        the valid vertices ``path[mask]`` (so each vertex is encoded once however many pairs it is in)."""
        B, L = mask.shape
        flat = (mask.flatten().cumsum(0) - 1).view(B, L)  # path[b, t]'s row in path[mask] (valid positions)
        rows = torch.arange(B, device=mask.device)
        goal = flat[rows, lengths - 1]  # [B]
        if self.relabel == "forward":
            j = torch.arange(1, L, device=mask.device)
            sel = mask[:, 1:] & ((j % self.goal_stride == 0).unsqueeze(0)
                                 | (j.unsqueeze(0) == (lengths - 1).unsqueeze(1)))
            b, jj = sel.nonzero(as_tuple=True)
            jj = jj + 1
            return flat[b, 0], flat[b, jj], flat[b, 0], flat[b, 1]
        if self.relabel == "all":  # every (o_t, o_t+1) toward every later vertex o_j, j > t (stride k, and o_g)
            j = torch.arange(L, device=mask.device)
            later = j.view(1, L) > j.view(L, 1)  # [t, j]
            stride = (j % self.goal_stride == 0).unsqueeze(0) | (j.unsqueeze(0) == (lengths - 1).unsqueeze(1))
            sel = later.unsqueeze(0) & mask.unsqueeze(1) & stride.unsqueeze(1)  # [B, t, j]: j valid, so t + 1 too
            b, t, jj = sel.nonzero(as_tuple=True)
            return flat[b, t], flat[b, jj], flat[b, t], flat[b, t + 1]
        sel = mask[:, 1:]  # t = 0 .. n-2
        b, t = sel.nonzero(as_tuple=True)
        return flat[b, t], goal[b], flat[b, t], flat[b, t + 1]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        path, mask, lengths = self._paths(tensordict)
        s_obs, s_goal, t_obs, t_next = self._pair_rows(mask, lengths)
        vertices = path[mask]  # [V, *obs]: each path vertex once, encoded once per network (Siamese heads)
        with torch.no_grad(), self.inverse_model_params.to_module(self.inverse_model):
            z = self.inverse_model.encode(vertices)
            t_logits = self.inverse_model.scores_from_features(z[t_obs], z[t_next]) / self.teacher_temperature
        with self.goal_policy_params.to_module(self.goal_policy):
            z = self.goal_policy.encode(vertices)
            # index_select, not z[s_goal]: a reproducible backward (goals repeat; see UVPNLoss.forward)
            s_logits = self.goal_policy.scores_from_features(z.index_select(0, s_obs), z.index_select(0, s_goal))
        log_t, log_s = torch.log_softmax(t_logits, -1), torch.log_softmax(s_logits, -1)
        if self.kl_direction == "forward":
            kl = (log_t.exp() * (log_t - log_s)).sum(-1)
        else:
            kl = (log_s.exp() * (log_s - log_t)).sum(-1)
        out = TensorDict(loss_gred=reduce(kl, self.reduction))
        if self.train_inverse:
            k = self.tensor_keys
            obs = get_key(tensordict, k.observation, "GREDLoss(train_inverse=True)")
            nxt = get_key(tensordict, k.next_observation, "GREDLoss(train_inverse=True)")
            check_same_shape(obs, nxt, str(k.observation), str(k.next_observation))
            action = get_key(tensordict, k.action, "GREDLoss(train_inverse=True)")
            if action.dim() == 0 or obs.shape[: action.dim()] != action.shape:
                raise ValueError(f"{k.action} has shape {tuple(action.shape)}, which is not the batch shape of "
                                 f"{k.observation} {tuple(obs.shape)}")
            check_actions(action, self.num_actions, action.shape, str(k.action))
            with self.inverse_model_params.to_module(self.inverse_model):
                inv_logits = self.inverse_model.scores(obs, nxt)
            ce = F.cross_entropy(inv_logits.reshape(-1, self.num_actions), action.reshape(-1), reduction="none")
            out.set("loss_inverse", self.inverse_coef * reduce(_rows(ce, action.shape, self.reduction),
                                                                self.reduction))
            out.set("inverse_accuracy", (inv_logits.detach().argmax(-1) == action).float().mean())
        out.set("agreement", (s_logits.detach().argmax(-1) == t_logits.argmax(-1)).float().mean())
        out.set("num_pairs", torch.tensor(s_logits.shape[0]))
        return out
