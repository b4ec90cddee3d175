"""The simulated person's insertion strategy (MimicTouch section 3.1), one control step at a time.

`HumanStrategy.step(x, t, X_WE, pad_force, audio)` takes the strategy's state vector and what the
person senses now (the fingertip pose, the force on the gel, the sound) and returns the next state,
which holds the desired fingertip pose. The phases: settle (feel the grip's resting force), reach
above the hole as seen with the peg tilted, descend until the rim's touch is felt, slide towards the
hole by feel keeping a light axial load until the lowest edge drops over the rim, enter (go on to
the hole's centre as that drop locates it), straighten, push to depth (searching in a small spiral
while stuck); then done, or give up (lift away) when the slide finds no drop or time runs out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from mimictouch_drake.demos.human.peg_geometry import (fingertip_for_point, lowest_rim_point,
                                                       step_towards)
from mimictouch_drake.demos.human.style import CARELESS, HumanStyle

SETTLE, REACH, DESCEND, SLIDE, ENTER, STRAIGHTEN, PUSH, DONE, GIVE_UP = range(9)
PHASE_NAMES = ("settle", "reach", "descend", "slide", "enter", "straighten", "push", "done",
               "give_up")

# The state vector: phase, its start time, the desired pose of E in world (position, quaternion
# wxyz), the tilt being straightened, the resting pad force, the height where touch was felt, the
# slide coordinate where the edge dropped, the slide travel, the last time the push went deeper,
# the deepest E height so far, the time spent searching.
_PHASE, _T0, _P, _Q, _TILT, _F0, _ZTOUCH, _SDROP, _TRAVEL, _STUCK_T, _BEST, _WIGGLE = (
    0, 1, slice(2, 5), slice(5, 9), 9, slice(10, 13), 13, 14, 15, 16, 17, 18)
STATE_SIZE = 19


@dataclass
class _Now:
    """What one step knows: times, the sensed fingertip pose in F, the felt load, the desired pose."""

    t: float
    t_phase: float
    X_FE: RigidTransform
    load: float
    loud: bool
    p_F: np.ndarray
    R_F: RotationMatrix


class HumanStrategy:
    """The strategy's parameters: the hole as the person saw it (`X_WF_seen`), the demo's style,
    the peg (bottom `peg_bottom_offset` along E's z, radius `peg_radius`), the hole as the person
    knows it (radius), the control period `dt`, and the thresholds of touch (N), slide load (N) and
    drop (m). With `blank_touch` the pad force reads zero. After `give_up_time` s the person stops
    trying and lifts the peg away."""

    def __init__(self, *, X_WF_seen: RigidTransform, X_WE_start: RigidTransform, style: HumanStyle,
                 peg_bottom_offset: float, peg_radius: float, hole_radius: float, dt: float,
                 blank_touch: bool, touch_threshold: float, slide_load: float,
                 drop_threshold: float, insert_depth: float, push_lead: float, give_up_time: float,
                 audio_chunk: int):
        self._X_WF, self._X_FW = X_WF_seen, X_WF_seen.inverse()
        self._peg = {"offset": peg_bottom_offset, "radius": peg_radius}
        self._r_hole, self._style, self._dt, self._blank = hole_radius, style, dt, blank_touch
        self._thr, self._load, self._drop = touch_threshold, slide_load, drop_threshold
        self._insert_depth, self._push_lead, self._give_up_time = insert_depth, push_lead, give_up_time
        self._audio_chunk = audio_chunk
        # The slide direction u (in F): from the start towards the hole, horizontal, plus noise.
        p_FE0 = self._X_FW @ X_WE_start.translation()
        u = -p_FE0[:2] / max(np.linalg.norm(p_FE0[:2]), 1e-6)
        c, s = np.cos(style.azimuth_noise), np.sin(style.azimuth_noise)
        self._u = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], 0.0])
        self._a = np.cross([0.0, 0.0, 1.0], self._u)
        # Upright orientation in F: E's z into the hole, keeping the start's yaw.
        R_FE0 = (self._X_FW.rotation() @ X_WE_start.rotation()).matrix()
        yaw = np.arctan2(R_FE0[1, 0], R_FE0[0, 0])
        self._R_F_upright = RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeXRotation(np.pi)
        self._x0 = np.zeros(STATE_SIZE)
        self._x0[_P] = X_WE_start.translation()
        self._x0[_Q] = X_WE_start.rotation().ToQuaternion().wxyz()
        self._x0[_BEST] = np.inf

    def initial_state(self) -> np.ndarray:
        return self._x0.copy()

    @staticmethod
    def phase(x: np.ndarray) -> int:
        return int(x[_PHASE])

    @staticmethod
    def desired_pose(x: np.ndarray) -> RigidTransform:
        """The desired pose of E in world that the state holds."""
        return RigidTransform(RotationMatrix(Quaternion(x[_Q] / np.linalg.norm(x[_Q]))), x[_P])

    # Geometry in the seen hole frame F.
    def _R_target(self, tilt: float) -> RotationMatrix:
        return RotationMatrix(AngleAxis(tilt, self._a)) @ self._R_F_upright

    def _lowest(self, X_FE: RigidTransform) -> np.ndarray:
        return lowest_rim_point(X_FE, **self._peg)

    def _fingertip(self, R_FE: RotationMatrix, p_FL: np.ndarray, lowest: bool) -> np.ndarray:
        return fingertip_for_point(R_FE, p_FL, lowest=lowest, **self._peg)

    def _centre(self, x: np.ndarray) -> np.ndarray:
        """Where the person believes the hole's centre is (F): where the edge's drop over the rim
        puts it; a careless person, who did not slide, takes the point where the edge touched."""
        if self._style.kind == CARELESS:
            return x[_SDROP] * self._u
        return (x[_SDROP] + self._r_hole) * self._u

    def step(self, x: np.ndarray, t: float, X_WE: RigidTransform, pad_force: np.ndarray,
             audio: np.ndarray) -> np.ndarray:
        """The next state, from the state `x` at time `t` and what is sensed now."""
        x = np.array(x, dtype=float)
        force = np.zeros(3) if self._blank else np.asarray(pad_force, dtype=float)
        audio = np.asarray(audio)
        phase = int(x[_PHASE])
        now = _Now(t=t, t_phase=t - x[_T0], X_FE=self._X_FW @ X_WE,
                   load=float(np.linalg.norm(force - x[_F0])),
                   loud=float(np.sqrt(np.mean(audio[-self._audio_chunk:] ** 2))) > 0.02,
                   p_F=self._X_FW @ x[_P],
                   R_F=self._X_FW.rotation() @ RotationMatrix(Quaternion(x[_Q] / np.linalg.norm(x[_Q]))))
        s = self._style.speed
        move = {"p": now.p_F, "R": now.R_F, "v": 0.12 * s, "w": 1.2 * s, "phase": phase}
        if t > self._give_up_time and phase not in (DONE, GIVE_UP):
            move["phase"] = GIVE_UP
        elif phase == SETTLE:
            x[_F0] = force if now.t_phase < self._dt else 0.8 * x[_F0] + 0.2 * force
            if now.t_phase >= 0.25:
                move["phase"] = REACH
        else:
            handler = {REACH: self._reach, DESCEND: self._descend, SLIDE: self._slide,
                       ENTER: self._enter, STRAIGHTEN: self._straighten, PUSH: self._push,
                       GIVE_UP: self._give_up}.get(phase)
            if handler is not None:
                handler(x, now, move)
        p_new, q_new = step_towards(now.p_F, now.R_F.ToQuaternion().wxyz(), move["p"], move["R"],
                                    move["v"], move["w"], self._dt)
        x[_P] = self._X_WF @ p_new
        x[_Q] = (self._X_WF.rotation() @ RotationMatrix(Quaternion(q_new))).ToQuaternion().wxyz()
        if phase == REACH and move["phase"] == DESCEND:
            x[_TILT] = self._style.tilt
        if move["phase"] != phase:
            x[_PHASE], x[_T0] = move["phase"], t
        return x

    def _reach(self, x, now: _Now, move: dict) -> None:
        style = self._style
        rim = -self._u * (self._r_hole + style.gap)
        move["R"] = self._R_target(style.tilt)
        p = self._fingertip(move["R"], rim + [0, 0, 0.012], lowest=True)
        wandering = style.detour != (0.0, 0.0) and now.t_phase < 1.0
        if wandering:  # up and aside first, then on to above the rim
            p = p + np.array([style.detour[0], style.detour[1], 0.03])
        move["p"] = p
        reached = np.linalg.norm(p - now.p_F) < 1e-4 and not wandering
        err = np.linalg.norm(now.X_FE.translation() - now.p_F)
        if reached and err < 0.003 and now.t_phase > 0.3 + style.hesitations[0]:
            move["phase"] = DESCEND

    def _descend(self, x, now: _Now, move: dict) -> None:
        # Down until the touch is felt (never more than 3 cm below the rim as seen).
        s = self._style.speed
        p = now.p_F + np.array([0.0, 0.0, -0.04 * s * self._dt])
        if self._lowest(RigidTransform(now.R_F, p))[2] < -0.03:
            p = now.p_F
        move["p"], move["v"] = p, 0.04 * s
        # By eye the peg must be touching by now: go on as if it were (only without touch).
        believed = self._lowest(RigidTransform(now.R_F, now.p_F))[2] < -0.005
        if now.load > self._thr or believed:
            x[_ZTOUCH] = now.X_FE.translation()[2]
            x[_TRAVEL] = 0.0
            move["phase"] = STRAIGHTEN if self._style.kind == CARELESS else SLIDE
            x[_SDROP] = self._lowest(now.X_FE) @ self._u

    def _slide(self, x, now: _Now, move: dict) -> None:
        style = self._style
        if now.t_phase >= style.hesitations[1]:
            speed = 0.03 * style.speed * (0.5 if now.loud else 1.0)
            dz = float(np.clip(-0.01 * (self._load - now.load), -0.02, 0.02)) * self._dt
            move["p"] = now.p_F + speed * self._dt * self._u + np.array([0.0, 0.0, dz])
            move["v"] = 0.1
            x[_TRAVEL] += speed * self._dt
        if now.X_FE.translation()[2] < x[_ZTOUCH] - self._drop:
            x[_SDROP] = self._lowest(now.X_FE) @ self._u
            move["phase"] = ENTER
        elif x[_TRAVEL] > style.give_up_travel:
            move["phase"] = GIVE_UP

    def _enter(self, x, now: _Now, move: dict) -> None:
        # The lowest edge is over the rim: carry on to where the hole's centre must be.
        centre_u = x[_SDROP] + self._r_hole
        if self._lowest(RigidTransform(now.R_F, now.p_F)) @ self._u < centre_u:
            move["p"] = (now.p_F + 0.03 * self._style.speed * self._dt * self._u
                         + np.array([0.0, 0.0, -0.01 * self._dt]))
            move["v"] = 0.1
        else:
            move["phase"] = STRAIGHTEN

    def _straighten(self, x, now: _Now, move: dict) -> None:
        style, dt = self._style, self._dt
        if now.t_phase >= style.hesitations[2]:
            x[_TILT] = max(0.0, x[_TILT] - 0.6 * style.speed * dt) if x[_TILT] > 0 else 0.0
        if now.t_phase < dt * 1.5:
            x[_TILT] = float(np.arccos(np.clip(-now.R_F.col(2)[2], -1.0, 1.0)))
        move["R"] = self._R_target(x[_TILT])
        lowest = self._lowest(now.X_FE)
        target_B = self._centre(x)
        target_B[2] = min(0.0, lowest[2])
        move["p"] = self._fingertip(move["R"], target_B, lowest=False)
        move["w"], move["v"] = 2.0, 0.08
        if x[_TILT] <= 0.0 and np.linalg.norm(move["p"] - now.p_F) < 1e-3:
            move["phase"] = PUSH
            x[_BEST], x[_STUCK_T] = now.X_FE.translation()[2], now.t

    def _push(self, x, now: _Now, move: dict) -> None:
        X_FE = now.X_FE
        depth = -(X_FE.translation()[2] + self._peg["offset"] * X_FE.rotation().col(2)[2])
        if X_FE.translation()[2] < x[_BEST] - 0.001:
            x[_BEST], x[_STUCK_T] = X_FE.translation()[2], now.t
        z_min = X_FE.translation()[2] - self._push_lead
        p = np.array([now.p_F[0], now.p_F[1],
                      max(z_min, now.p_F[2] - 0.04 * self._style.speed * self._dt)])
        if now.t - x[_STUCK_T] > 0.3:
            # Stuck on the rim: feel around in a small spiral while pushing.
            x[_WIGGLE] += self._dt
            r = min(0.004, 0.002 + 0.002 * x[_WIGGLE])
            angle = 12.0 * x[_WIGGLE]
            if self._style.kind == CARELESS:
                r *= 0.3  # a half-hearted wiggle
            centre = self._fingertip(now.R_F, self._centre(x), lowest=False)[:2]
            p[:2] = centre + r * np.array([np.cos(angle), np.sin(angle)])
        move["p"], move["R"], move["v"] = p, self._R_target(0.0), 0.1
        if depth >= self._insert_depth:
            move["phase"] = DONE

    def _give_up(self, x, now: _Now, move: dict) -> None:
        move["p"] = now.p_F + np.array([0.0, 0.0, 0.05 * self._dt])
