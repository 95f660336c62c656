"""The per-character state of the controller: one dataclass of arrays whose first axis is the
character, plus the shared ball's few values. Every stage reads and writes these fields and
nothing else; `pack` / `restore_rows` are what the non-finite recovery snapshots."""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields

import numpy as np

from .. import quat
from ..features import CONTROL_PER_KEY, PHASE_KEYS, PHASE_PER_BONE, POSTURE_PER_BONE
from .encode import PAST, SAMPLES


@dataclass
class CharacterState:
    """(N, ...) arrays, world frame (Blender axes, metres)."""

    # root, heading and spin
    root_pos: np.ndarray  # (N, 3) the root on the floor
    root_yaw: np.ndarray  # (N,) facing angle
    heading: np.ndarray  # (N,) where the controls' travel frame points (turn integrates it)
    spin_offset: np.ndarray  # (N,) spin angle so far
    spin_goal: np.ndarray  # (N,) the whole revolution a released spin finishes at
    spin_speed: np.ndarray  # (N,) rad/s, signed (positive: left)
    spin_weight: np.ndarray  # (N,) 0: the network's own root motion, 1: the spin's
    spin_velocity: np.ndarray  # (N, 2) the world travel velocity held during a spin
    pivot_side: np.ndarray  # (N,) the foot the spin pivots on (0 left, 1 right, -1 the root)
    spin_step: np.ndarray  # (N,) this frame's spin turn
    heading_step: np.ndarray  # (N,) this frame's heading turn
    pivot_weight: np.ndarray  # (N,) 1: turning about the planted foot, 0: about the root
    # steal
    steal_weight: np.ndarray  # (N,) the steal's arm IK, 0..1
    steal_side: np.ndarray  # (N,) the stealing hand (0 left, 1 right)
    steal_block: np.ndarray  # (N,) seconds until the character may steal (it just lost the ball)
    pending_turn: np.ndarray  # (N,) a per-step turn not yet spread over frames
    facing_lag: np.ndarray  # (N,) the commanded facing (heading + spin) less the root's, unwrapped: its sign says which way round to turn
    target_velocity: np.ndarray  # (N, 2) the controls' travel velocity for the next sample, world (root_follow)
    follow_step: np.ndarray  # (N, 2) how far root_follow moved the root this frame (a held ball goes with it)
    style_weight: np.ndarray  # (N,) how much of its style's noise a character gets now (less while it misses the command), 0..1
    # histories (30 Hz samples) and predictions
    traj: np.ndarray  # (N, 61, 17) control rows: -1 s .. now .. +1 s
    ball_hist: np.ndarray  # (N, 31, 3) ball positions -1 s .. now
    ball_vel_hist: np.ndarray  # (N, 31, 3)
    contact_hist: np.ndarray  # (N, 31, C)
    phase_hist: np.ndarray  # (N, 31, C, 2)
    phase_future: np.ndarray  # (N, 7, C, 2) the phases of the keys now .. +1 s
    posture: np.ndarray  # (N, B, 12) posture rows (core.features.POSTURE_FIELDS), world
    local_rot: np.ndarray  # (N, J, 4) the pose
    # ball
    ball_free: np.ndarray  # (N,) in flight / on the floor
    ball_pos: np.ndarray  # (N, 3)
    ball_vel: np.ndarray  # (N, 3)
    since_release: np.ndarray  # (N,) seconds since the ball left the hands
    shoot_time: np.ndarray  # (N,) seconds shoot has been held (negative: this press has shot)
    shot_clock: np.ndarray  # (N,) seconds since the press that armed a shot (negative: none armed)
    shot_low: np.ndarray  # (N,) the held ball's lowest height since that press
    shot_high: np.ndarray  # (N,) its highest since that lowest
    hand_weight: np.ndarray  # (N,) how much the character's hands hold its ball, 0 (free flight) .. 1
    hand_grip: np.ndarray  # (N, 2) how much each palm wants onto the ball's surface (the ball stage), 0 .. 1
    hand_reach: np.ndarray  # (N, 2) how much it is (the arm IK's weight, following hand_grip smoothly)
    palms_shown: np.ndarray  # (N, 2, 3) the palms as last shown (after the arm IK onto the ball)
    dribble_top: np.ndarray  # (N,) the highest the ball's centre was in the hand this touch (a push returns it there)
    dribble_spot: np.ndarray  # (N, 2) where on the floor it was then, in the root frame
    pushed: np.ndarray  # (N,) a dribble push's ball on its way down (no hand takes it before the bounce)
    letting_go: np.ndarray  # (N,) a palm on top is letting go of the ball on its way down
    picking_up: np.ndarray  # (N,) an armed shot's hands reach down for a ball out of them (until they hold it)
    contacts: np.ndarray  # (N, C) predicted contacts, 0..1
    actions: np.ndarray  # (N, 5) predicted actions
    # foot locks
    lock_pos: np.ndarray  # (N, 2, 3) where each foot end is held
    lock_weight: np.ndarray  # (N, 2)
    locked: np.ndarray  # (N, 2) a contact holds the lock
    unlocked_s: np.ndarray  # (N, 2) seconds since it let go
    toe_last: np.ndarray  # (N, 2, 3) the network's foot ends last frame (their speed: a swing's clearance)
    toe_known: np.ndarray  # (N,) toe_last holds a frame
    plant_weight: np.ndarray  # (N, 2) how far a locked foot is brought down onto the floor, 0..1
    hip_need: np.ndarray  # (N,) how much lower the hips had to be for the planted feet (-1e3: none planted)
    hip_drop: np.ndarray  # (N,) how far the hips are lowered for them
    # the posed result
    root_translation: np.ndarray  # (N, 3) the root joint's translation
    g_rot: np.ndarray  # (N, J, 4) world rotations
    g_pos: np.ndarray  # (N, J, 3) world positions

    @classmethod
    def start(cls, n: int, joints: int, bones: int, contacts: int, labels: int) -> "CharacterState":
        zeros = np.zeros
        return cls(
            root_pos=zeros((n, 3)), root_yaw=zeros(n), heading=zeros(n), spin_offset=zeros(n), spin_goal=zeros(n),
            spin_speed=zeros(n), spin_weight=zeros(n), spin_velocity=zeros((n, 2)), pivot_side=np.full(n, -1),
            spin_step=zeros(n), heading_step=zeros(n), pivot_weight=zeros(n), steal_weight=zeros(n),
            steal_side=zeros(n, dtype=int), steal_block=zeros(n), pending_turn=zeros(n), facing_lag=zeros(n), target_velocity=zeros((n, 2)), follow_step=zeros((n, 2)), style_weight=np.ones(n),
            traj=zeros((n, SAMPLES, CONTROL_PER_KEY)), ball_hist=zeros((n, PAST + 1, 3)),
            ball_vel_hist=zeros((n, PAST + 1, 3)), contact_hist=zeros((n, PAST + 1, contacts)),
            phase_hist=zeros((n, PAST + 1, contacts, PHASE_PER_BONE)),
            phase_future=zeros((n, PHASE_KEYS, contacts, PHASE_PER_BONE)), posture=zeros((n, bones, POSTURE_PER_BONE)),
            local_rot=np.broadcast_to(quat.identity(), (n, joints, 4)).copy(), ball_free=zeros(n, dtype=bool),
            ball_pos=zeros((n, 3)), ball_vel=zeros((n, 3)), since_release=np.full(n, NEVER_S), shoot_time=zeros(n),
            shot_clock=np.full(n, -1.0), shot_low=np.full(n, NEVER_S), shot_high=np.full(n, -NEVER_S),
            hand_weight=zeros(n), hand_grip=zeros((n, 2)), hand_reach=zeros((n, 2)), palms_shown=zeros((n, 2, 3)),
            dribble_top=zeros(n), dribble_spot=zeros((n, 2)),
            pushed=zeros(n, dtype=bool), letting_go=zeros(n, dtype=bool), picking_up=zeros(n, dtype=bool),
            contacts=zeros((n, contacts)), actions=zeros((n, labels)), lock_pos=zeros((n, 2, 3)),
            lock_weight=zeros((n, 2)), locked=zeros((n, 2), dtype=bool), unlocked_s=zeros((n, 2)), toe_last=zeros((n, 2, 3)),
            toe_known=zeros(n, dtype=bool), plant_weight=zeros((n, 2)), hip_need=np.full(n, -1e3), hip_drop=zeros(n),
            root_translation=zeros((n, 3)), g_rot=np.broadcast_to(quat.identity(), (n, joints, 4)).copy(),
            g_pos=zeros((n, joints, 3)))

    def pack(self) -> np.ndarray:
        """The whole state as one (N, values) float array (one copy per frame: cheap)."""
        n = len(self.root_pos)
        return np.concatenate([getattr(self, f.name).reshape(n, -1) for f in fields(self)], axis=1, dtype=float)

    def restore_rows(self, packed: np.ndarray, rows: np.ndarray) -> None:
        """Characters `rows` back to a `pack`ed state; each field becomes a fresh array (never one a
        snapshot shares)."""
        n, start = len(self.root_pos), 0
        for f in fields(self):
            current = np.array(getattr(self, f.name))
            size = current.size // n
            current[rows] = packed[rows, start:start + size].reshape((len(rows),) + current.shape[1:])
            setattr(self, f.name, current)
            start += size


NEVER_S = 1e9  # "seconds since" for what has not happened


@dataclass
class SharedBall:
    """One ball for all characters: who owns it, and a steal's hand-over from palm to network."""

    owner: int | None = None
    handover_left: float = 0.0  # seconds of the hand-over still to go
    handover_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # ball - palm when stolen

    def copy(self) -> "SharedBall":
        return SharedBall(self.owner, self.handover_left, copy.copy(self.handover_offset))
