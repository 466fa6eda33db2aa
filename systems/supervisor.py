"""Supervisor: the task phases of the two-step assembly (pick the back shell, place it on the phone)."""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.systems.servo_inputs import ServoMode
from eyehand.vision import parts
from eyehand.vision.se3 import rotation_log

PHASES = ("approach", "descend", "seal", "lift", "transfer", "align", "place", "release", "retreat", "done",
          "failed")
APPROACH, DESCEND, SEAL, LIFT, TRANSFER, ALIGN, PLACE, RELEASE, RETREAT, DONE, FAILED = range(len(PHASES))

# The tool's grasp of the shell (eyehand.vision.parts.X_SG_GRASP), as a RigidTransform.
X_SG_GRASP = RigidTransform(parts.X_SG_GRASP)


@dc.dataclass
class SupervisorParams:
    """Heights (m), tolerances (m, deg), dwell times and timeouts (s) of the task phases."""

    period: float = 0.01  # update period (s)
    look_time: float = 0.1  # the tool holds still this long at the start, while the first estimates arrive (s)
    approach_height: float = 0.05  # above the grasp, before descending
    press_depth: float = 0.001  # how far below the face the cup is commanded when picking (m)
    place_press_depth: float = 0.0005  # how far below the seat the shell is commanded when placing (m)
    lift_height: float = 0.08
    transfer_height: float = 0.04  # above the seat at the end of the transfer
    # The transfer ends this far (m) from above the believed seat, horizontally, along the tool's x and y there:
    # with the pair on the tool, where both cameras see the phone's sight dots beside the carried shell.
    transfer_offset: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    align_height: float = 0.006  # above the seat for the fine alignment
    retreat_height: float = 0.06
    reach_tol: float = 0.001  # position tolerance for "reached" (m)
    reach_tol_deg: float = 0.5
    align_tol: float = 0.0002  # tighter tolerance of the align phase (m)
    align_tol_deg: float = 0.1
    seat_tol: float = 0.0001  # the shell counts as seated within this height of its seat (m)
    seal_dwell: float = 0.2  # sealed this long before lifting (s)
    release_dwell: float = 0.4  # suction off this long before retreating (s)
    timeout: float = 6.0  # any phase longer than this fails the task (s)
    # Closed-loop place: the align phase is a visual servo (an IbvsController enabled by servo_enable, done when
    # its servo_converged input is 1), and the place descent, release and retreat move relative to where the
    # servo left the tool; align_height is then the servo's hover above the seat.
    servo_place: bool = False
    # Closed-loop pick: the approach phase is a visual servo too (servo_enable 2), and the descent, seal and lift
    # move relative to where it left the tool.
    servo_pick: bool = False
    # servo_pick: the servo takes the tool from the look itself, with no open-loop approach (its straight path in
    # the cameras keeps the shell where the exact approach would, clear of the cup: an open-loop approach off by
    # the believed pose's error can end with the cup hiding the shell's holes).
    servo_pick_from_look: bool = False
    # servo_pick: with a height > 0 (m), the pick's servo first hovers this much higher, then a straight probe down
    # by it (servo_enable 4) lets the servo measure the world's vertical in its own view, then the servo again.
    pick_probe_height: float = 0.0
    servo_overtravel: float = 0.01  # after the pick's servo, descend up to this far past the expected contact (m)
    place_overtravel: float = 0.002  # after the place servo, likewise (small: the shell must not be rammed)
    probe_height: float = 0.008  # servo_place: the first servo hovers this much higher, then a straight probe down
    probe_dwell: float = 0.12  # at the probe's end, still this long so the cameras see it there (s)
    stall_speed: float = 0.005  # a descent slower than this has stopped on contact (m/s)
    # Carrying the shell (lift to place) with the cup's pull below this fails the task at once, the tool held
    # still: a vacuum fault, caught before the shell falls or is flung (N; nominal 20, the shell weighs 0.3).
    min_pull: float = 5.0
    # servo_place with a transfer_offset: while the place servo has nothing to steer on (its servo_lost input: the
    # phone's dots neither through the holes nor beside the shell, no goal kept) for search_dwell s at the start of
    # the align phase, the tool searches along the offset's line about where the transfer ended, search_step (m)
    # back, then forward, then twice as far back, ... (the phone nearer than believed, the shell covering its dots;
    # or further, its dots out of view), up to search_max (m) either way; then the task fails, saying so.
    # 0 turns the search off.
    search_step: float = 0.01
    search_dwell: float = 0.3
    search_max: float = 0.04
    # Measure the grasp at the end of the seal (the shell still where it was seen: for X_WS from one look)
    # rather than at the end of the lift (for a live X_WS, which follows the carried shell).
    grasp_at_seal: bool = False


@dc.dataclass
class _State:
    phase: int = APPROACH
    t_start: float = 0.0
    log: tuple = ()  # ((phase name, start time (s)), ...)
    X_SG_held: RigidTransform | None = None  # grasp measured at the end of the lift (or seal)
    X_WG_servoed: RigidTransform | None = None  # the tool where the place servo left it (servo_place)
    X_WG_approached: RigidTransform | None = None  # the tool where the approach servo left it (servo_pick)
    refining: bool = False  # servo_pick: the open-loop approach is done and the servo refines it
    X_WG_contact: RigidTransform | None = None  # the tool when the cup sealed or the shell stopped on its seat
    z_previous: float | None = None  # the tool's height at the previous update (place descent, servo_place)
    align_step: int = 0  # servo_place: 0 servo high, 1 probe down, 2 servo at the hover
    t_probed: float | None = None  # when the probe reached its depth
    pick_step: int = 0  # servo_pick with pick_probe_height: 0 servo high, 1 probe down, 2 servo at the approach
    t_pick_probed: float | None = None  # when the pick's probe reached its depth
    t_sealed: float | None = None
    searched: int = 0  # servo_place: how many search steps the align phase has taken
    X_WG_search0: RigidTransform | None = None  # where the search started (the transfer's end)
    searching: bool = False  # a search step under way (pose control; the servo off)
    t_lost: float | None = None  # since when the place servo has had nothing to steer on
    t_seen: float | None = None  # since when it has had something (after a search step)
    found: bool = False  # the search found the servo's target
    waiting: str = ""  # what the phase holds still for (a part never seen), "" when it is not waiting
    notes: tuple = ()  # ((time (s), text), ...): what the phases did unusually
    failure: str = ""


class Supervisor(LeafSystem):
    """Sequences the assembly: approach, descend, seal, lift, transfer, align, place, release, retreat.

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - X_WG
        - X_WS
        - X_WP
        - X_WS_valid
        - X_WP_valid
        - suction_status
        - servo_converged (servo_place or servo_pick)
        - servo_lost (servo_place or servo_pick)
        output_ports:
        - X_WG_command
        - suction_command
        - phase
        - servo_enable
        - twist_active

    Frames: W world; G tool (cup face); S back shell (top-face centre); P phone body (top-face centre). X_WS and
    X_WP are the poses the supervisor believes (ground truth, or a vision estimate); the goal is the shell
    seated on the phone, X_PS = X_PS_seated.

    For the first ``look_time`` s the tool holds where it is while the first estimates arrive; then the
    approach target follows the shell's believed pose, and every later phase keeps the target computed when it
    began. The phase
    (abstract state) advances on periodic updates every ``params.period`` s: a motion phase ends
    when the measured tool pose X_WG is within tolerance of its target; the seal phase when the cup has been
    sealed for ``seal_dwell``; the place descent when the held shell (tool pose times the inverse of the grasp
    measured at the lift) is within ``seat_tol`` of its seat height or below it (pressed); the release phase
    after ``release_dwell``. A phase lasting longer than
    ``timeout`` moves to "failed", and the tool then holds still. The grasp X_SG actually obtained is measured
    at the end of the lift (or, with ``grasp_at_seal``, at the end of the seal, the shell still where a single
    look saw it), and the place target is
    X_WG = X_WP X_PS_seated X_SG_held, so a grasp offset does not become a placement error. ``phase`` is the
    phase index into PHASES; ``phase_log(context)`` gives each phase with its start time (s).

    ``X_WS_valid`` and ``X_WP_valid`` are 1 once the part's believed pose has been measured. A phase that would
    move towards a part never seen (the open-loop approach to the shell, the transfer to the phone) holds the
    tool still until it is, and fails with that reason when it times out; a grasp measured when the shell's pose
    was never estimated (a servo took the cup to it) is the nominal X_SG_GRASP. ``notes(context)`` lists each
    such event with its time.

    With ``params.servo_place`` the align phase hands the tool to a visual servo in three steps: the servo
    (``servo_enable`` 1) to ``probe_height`` above the hover; when ``servo_converged``, a probe (``servo_enable``
    3, the tool straight down by probe_height under pose control, then still for ``probe_dwell``) in which the
    servo measures how the marks move in the images per metre of height; then the servo again, to the hover
    ``align_height`` above the seat; the phase ends when it converges. ``twist_active`` is 1 while the servo
    drives the tool (``servo_enable`` 1 or 2). The place descent then moves the tool straight down from where
    the servo left it until the descent stalls on the seat (slower than ``stall_speed`` after at least half the
    hover); release and retreat start from that contact pose. With ``params.servo_pick`` the approach, once
    the open-loop approach has reached the believed pose (the cup is then in view), is refined by a servo
    (``servo_enable`` 2; with ``servo_pick_from_look`` the servo takes over at the end of the look, with no
    open-loop approach); with ``pick_probe_height`` > 0, once that servo converges (hovering that much higher)
    the tool goes straight down by it under pose control (``servo_enable`` 4), stays still for ``probe_dwell``,
    and the servo takes over again until it converges; the descent then runs straight down until the cup seals,
    and the seal and lift start from that contact pose. The believed poses, wrong by the calibration error,
    then enter only the coarse moves. The transfer ends ``transfer_offset`` (along the tool's x and y) from
    above the believed seat. The believed seat can be some 30 mm off under a wrong calibration (10 mm and 3 deg
    of hand-eye error at 0.4 m): when the place servo then has nothing to steer on (``servo_lost``: the carried
    shell covers the phone's dots, or they lie out of view) for ``search_dwell``, the align phase searches along
    the offset's line under pose control (``servo_enable`` 0), ``search_step`` back from where the transfer ended,
    then as far forward, then twice as far back, and so on, each step noted, until the servo sees its target (the
    phase's clock then restarts: the search was progress) or ``search_max`` is spent either way (then the task
    fails, saying so).
    """

    def __init__(self, *, X_PS_seated: RigidTransform, params: SupervisorParams | None = None):
        super().__init__()
        self.params = params or SupervisorParams()
        offset = np.asarray(self.params.transfer_offset, float)
        if offset.shape != (2,) or not np.isfinite(offset).all():
            raise ValueError(f"transfer_offset: expected 2 finite numbers (m) (got {self.params.transfer_offset})")
        if not self.params.pick_probe_height >= 0:
            raise ValueError(f"pick_probe_height: must be >= 0 (got {self.params.pick_probe_height})")
        for name in ("search_step", "search_dwell", "search_max"):
            value = getattr(self.params, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0 (got {value})")
        self._search = self.params.servo_place and self.params.search_step > 0 and np.linalg.norm(offset) > 0

        self.period_s = self.params.period
        self._X_PS_seated = X_PS_seated
        pose = AbstractValue.Make(RigidTransform())
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", pose)
        self._X_WS_port = self.DeclareAbstractInputPort("X_WS", pose)
        self._X_WP_port = self.DeclareAbstractInputPort("X_WP", pose)
        self._X_WS_valid_port = self.DeclareVectorInputPort("X_WS_valid", 1)
        self._X_WP_valid_port = self.DeclareVectorInputPort("X_WP_valid", 1)
        self._status_port = self.DeclareVectorInputPort("suction_status", 5)
        servo = self.params.servo_place or self.params.servo_pick
        self._converged_port = self.DeclareVectorInputPort("servo_converged", 1) if servo else None
        self._lost_port = self.DeclareVectorInputPort("servo_lost", 1) if servo else None
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period_s, 0.0, self._update)
        self._X_WGd_index = self.DeclareAbstractState(AbstractValue.Make(RigidTransform()))
        ticket = {self.abstract_state_ticket(self._state_index), self.abstract_state_ticket(self._X_WGd_index)}
        self._command_port = self.DeclareAbstractOutputPort(
            "X_WG_command", lambda: AbstractValue.Make(RigidTransform()), self._calc_command,
            prerequisites_of_calc=ticket)
        self._suction_port = self.DeclareVectorOutputPort("suction_command", 1, self._calc_suction,
                                                          prerequisites_of_calc=ticket)
        self._phase_port = self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc=ticket)
        self._servo_port = self.DeclareVectorOutputPort("servo_enable", 1, self._calc_servo,
                                                        prerequisites_of_calc=ticket)
        self._twist_port = self.DeclareVectorOutputPort(
            "twist_active", 1, lambda context, output: output.SetFromVector(
                [1.0 if self._servo_port.Eval(context)[0] in (1.0, 2.0) else 0.0]), prerequisites_of_calc=ticket)

    def X_WG_input_port(self):
        return self._X_WG_port

    def X_WS_input_port(self):
        return self._X_WS_port

    def X_WP_input_port(self):
        return self._X_WP_port

    def X_WS_valid_input_port(self):
        return self._X_WS_valid_port

    def X_WP_valid_input_port(self):
        return self._X_WP_valid_port

    def suction_status_input_port(self):
        return self._status_port

    def X_WG_command_output_port(self):
        return self._command_port

    def suction_command_output_port(self):
        return self._suction_port

    def phase_output_port(self):
        return self._phase_port

    def servo_enable_output_port(self):
        return self._servo_port

    def twist_active_output_port(self):
        return self._twist_port

    def servo_converged_input_port(self):
        if self._converged_port is None:
            raise RuntimeError("servo_converged: this Supervisor was made without servo_place or servo_pick")
        return self._converged_port

    def servo_lost_input_port(self):
        if self._lost_port is None:
            raise RuntimeError("servo_lost: this Supervisor was made without servo_place or servo_pick")
        return self._lost_port

    def phase_log(self, context) -> list[tuple[str, float]]:
        """Each phase entered, with its start time (s)."""
        return list(self._state(context).log)

    def notes(self, context) -> list[tuple[float, str]]:
        """What the phases did unusually (a part never seen, the nominal grasp assumed), with the time (s)."""
        return list(self._state(context).notes)

    def failure(self, context) -> str:
        """Why the task failed, or "" when it has not."""
        return self._state(context).failure

    def phase(self, context) -> str:
        return PHASES[self._state(context).phase]

    # Implementation.
    def _state(self, context) -> _State:
        return context.get_abstract_state(self._state_index).get_value()

    def _initialize(self, context, state):
        t = context.get_time()
        s = _State(phase=APPROACH, t_start=t, log=(("approach", t),))
        state.get_mutable_abstract_state(self._state_index).set_value(s)
        # Hold still until the first periodic update: the pose estimates may not be ready at initialisation.
        state.get_mutable_abstract_state(self._X_WGd_index).set_value(RigidTransform(self._X_WG_port.Eval(context)))

    def _probe(self, state, X_WG, err_m, t, step, t_probed, height, converged):
        """A probe between two servos, step after step: 0 the servo, which once converged sends the tool
        straight down by ``height`` (the cameras watching); 1 the probe, done ``probe_dwell`` after the tool
        got there; 2 the servo again. Returns the next (step, time the probe's depth was reached)."""
        p = self.params
        if step == 0 and converged:
            state.get_mutable_abstract_state(self._X_WGd_index).set_value(
                RigidTransform(X_WG.rotation(), X_WG.translation() - [0.0, 0.0, height]))
            return 1, t_probed
        if step == 1:
            if t_probed is None and err_m < p.align_tol:
                t_probed = t
            if t_probed is not None and t - t_probed >= p.probe_dwell:
                return 2, t_probed
        return step, t_probed

    def _search_step(self, context, state, new: _State, X_WG: RigidTransform, t: float) -> None:
        """The align phase's search (see the class docstring): updates ``new`` and, for a step, the command."""
        p = self.params
        if not self._lost_port.Eval(context)[0] > 0.5:
            new.t_lost = None
            new.t_seen = new.t_seen if new.t_seen is not None else t
            if new.searched and not new.found and t - new.t_seen >= p.search_dwell:
                new.found, new.t_start = True, t  # the servo has the phase's whole time again
                new.notes = new.notes + ((t, "align: the search found the servo's target"),)
            return
        new.t_seen = None
        new.t_lost = new.t_lost if new.t_lost is not None else t
        if t - new.t_lost < p.search_dwell:
            return
        k = new.searched + 1
        distance = (k + 1) // 2 * p.search_step * (1.0 if k % 2 else -1.0)  # back 1, forward 1, back 2, ...
        if abs(distance) > p.search_max + 1e-9:
            searched_mm = 1e3 * (k // 2) * p.search_step
            new.phase = FAILED
            new.failure = (f"align: the servo saw nothing to steer on after a search of {searched_mm:.0f} mm either "
                           "way along the transfer's offset")
            return
        if new.X_WG_search0 is None:
            new.X_WG_search0 = RigidTransform(X_WG)
        X0 = new.X_WG_search0
        offset = np.asarray(p.transfer_offset, float)
        step = X0.rotation().matrix()[:, :2] @ (distance * offset / np.linalg.norm(offset))
        state.get_mutable_abstract_state(self._X_WGd_index).set_value(
            RigidTransform(X0.rotation(), X0.translation() + [step[0], step[1], 0.0]))
        new.searched, new.searching, new.t_lost = k, True, None
        new.t_start = t  # each step is progress: the phase's timeout is for the servo
        new.notes = new.notes + ((t, f"align: the servo has nothing to steer on; search {k}: the tool "
                                     f"{1e3 * abs(distance):.0f} mm {'back' if distance > 0 else 'forward'} "
                                     "along the transfer's offset"),)

    def _carrying_fault(self, context, s: _State, t: float) -> str:
        """Why the shell, carried in the phase of ``s``, is no longer held safely, or "": the cup unsealed (the
        shell dropped), or its pull under min_pull (a vacuum fault, caught before the shell falls)."""
        if s.phase not in (LIFT, TRANSFER, ALIGN, PLACE):
            return ""
        status = self._status_port.Eval(context)
        if status[0] <= 0.5:
            return f"the shell was dropped during {PHASES[s.phase]} at t = {t:.3f} s"
        if status[2] < self.params.min_pull:
            return (f"the suction's pull fell to {status[2]:.2f} N (under min_pull, {self.params.min_pull:g} N) "
                    f"during {PHASES[s.phase]} at t = {t:.3f} s")
        return ""

    def _unseen(self, context, s: _State) -> str:
        """The part whose believed pose the phase of ``s`` would move towards but which has not been seen
        ("the shell", "the phone"), or ""."""
        p = self.params
        open_loop_approach = not (p.servo_pick and (p.servo_pick_from_look or s.refining))
        if s.phase == APPROACH and open_loop_approach and not self._X_WS_valid_port.Eval(context)[0] > 0.5:
            return "the shell"
        if s.phase == TRANSFER and not self._X_WP_valid_port.Eval(context)[0] > 0.5:
            return "the phone"
        return ""

    def _target(self, context, s: _State) -> RigidTransform:
        """The tool pose commanded in the phase of ``s``."""
        p = self.params
        if self._unseen(context, s):
            return self._X_WG_port.Eval(context)  # hold where the tool is until the part is seen
        X_WS = self._X_WS_port.Eval(context)
        X_WP = self._X_WP_port.Eval(context)

        def up(X, h):
            return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, h])

        if p.servo_pick and s.phase == DESCEND:
            # Straight down from where the approach servo left the tool until the cup seals (the servo's depth
            # comes through the believed calibration, so the descent goes up to servo_overtravel further).
            return up(s.X_WG_approached, -(p.approach_height + p.servo_overtravel))
        if p.servo_pick and s.phase in (SEAL, LIFT):
            return up(s.X_WG_contact, -p.press_depth if s.phase == SEAL else p.lift_height)
        if s.phase in (APPROACH, DESCEND, SEAL, LIFT):
            X_WG_grasp = X_WS @ X_SG_GRASP
            height = {APPROACH: p.approach_height, DESCEND: -p.press_depth, SEAL: -p.press_depth,
                      LIFT: p.lift_height}[s.phase]
            return up(X_WG_grasp, height)
        if p.servo_place and s.phase == PLACE:
            # Straight down from where the servo left the tool until the shell stops on its seat.
            return up(s.X_WG_servoed, -(p.align_height + p.place_overtravel))
        if p.servo_place and s.phase in (RELEASE, RETREAT):
            return up(s.X_WG_contact, -p.place_press_depth if s.phase == RELEASE else p.retreat_height)
        if s.phase in (TRANSFER, ALIGN, PLACE, RELEASE, RETREAT):
            X_WG_place = X_WP @ self._X_PS_seated @ (s.X_SG_held or X_SG_GRASP)
            height = {TRANSFER: p.transfer_height, ALIGN: p.align_height, PLACE: -p.place_press_depth,
                      RELEASE: -p.place_press_depth, RETREAT: p.retreat_height}[s.phase]
            X_WG_target = up(X_WG_place, height)
            if s.phase == TRANSFER:
                R_WG = X_WG_target.rotation().matrix()
                offset = R_WG[:, :2] @ np.asarray(p.transfer_offset, float)
                X_WG_target.set_translation(X_WG_target.translation() + [offset[0], offset[1], 0.0])
            return X_WG_target
        return self._X_WG_port.Eval(context)  # done or failed: hold where the tool is

    def _update(self, context, state):
        s = self._state(context)
        if s.phase in (DONE, FAILED):
            return
        t = context.get_time()
        p = self.params
        if s.phase == APPROACH and t < p.look_time:
            return  # look first: hold still until the estimates are in
        unseen = self._unseen(context, s)
        if unseen:
            # Never move towards a part that was not seen: hold still until it is, or fail when the phase times
            # out, saying why.
            waiting = f"{unseen} has not been seen"
            new = dc.replace(s, waiting=waiting)
            if s.waiting != waiting:
                new.notes = s.notes + ((t, f"{PHASES[s.phase]}: {waiting}; the tool holds still"),)
            fault = self._carrying_fault(context, s, t)
            if fault or t - s.t_start > p.timeout:
                new.phase = FAILED
                new.failure = fault or f"{PHASES[s.phase]} timed out after {p.timeout} s: {waiting}"
                new.t_start, new.log = t, s.log + ((PHASES[FAILED], t),)
                state.get_mutable_abstract_state(self._X_WGd_index).set_value(self._target(context, new))
            state.get_mutable_abstract_state(self._state_index).set_value(new)
            return
        if s.waiting:  # seen now: go on to the phase's target
            s = dc.replace(s, waiting="")
            state.get_mutable_abstract_state(self._X_WGd_index).set_value(self._target(context, s))
        if s.phase == APPROACH:
            # The approach follows the shell's estimate (the shell is on the table, in view); every later phase
            # keeps the target it computed on entry.
            if not s.refining:
                state.get_mutable_abstract_state(self._X_WGd_index).set_value(self._target(context, s))
        X_WGd = state.get_mutable_abstract_state(self._X_WGd_index).get_value()
        X_WG = self._X_WG_port.Eval(context)
        sealed = self._status_port.Eval(context)[0] > 0.5
        err_m = np.linalg.norm(X_WG.translation() - X_WGd.translation())
        err_deg = np.degrees(np.linalg.norm(rotation_log((X_WGd.rotation() @ X_WG.rotation().inverse()).matrix())))
        tol, tol_deg = ((p.align_tol, p.align_tol_deg) if s.phase == ALIGN and not s.searching
                        else (p.reach_tol, p.reach_tol_deg))
        reached = err_m < tol and err_deg < tol_deg
        elapsed = t - s.t_start
        new = dc.replace(s)
        advance = False
        if s.phase == DESCEND:
            advance = sealed
        elif s.phase == SEAL:
            if not sealed:
                new.t_sealed = None
            elif new.t_sealed is None:
                new.t_sealed = t
            advance = new.t_sealed is not None and t - new.t_sealed >= p.seal_dwell
        elif s.phase == APPROACH and p.servo_pick:
            # First open loop to the believed approach pose (the cup comes into view), then the servo; or the
            # servo from the look on.
            new.refining = s.refining or reached or p.servo_pick_from_look
            converged = s.refining and self._converged_port.Eval(context)[0] > 0.5
            if p.pick_probe_height > 0:
                new.pick_step, new.t_pick_probed = self._probe(
                    state, X_WG, err_m, t, s.pick_step, s.t_pick_probed, p.pick_probe_height, converged)
                new.notes = new.notes + _probe_notes("approach", s.pick_step, new.pick_step, p.pick_probe_height, t)
            advance = converged and (p.pick_probe_height == 0 or s.pick_step == 2)
        elif s.phase == ALIGN and p.servo_place and s.searching:
            new.searching = not reached  # the step done: the servo again
        elif s.phase == ALIGN and p.servo_place:
            converged = self._converged_port.Eval(context)[0] > 0.5
            new.align_step, new.t_probed = self._probe(
                state, X_WG, err_m, t, s.align_step, s.t_probed, p.probe_height, converged)
            new.notes = new.notes + _probe_notes("align", s.align_step, new.align_step, p.probe_height, t)
            advance = s.align_step == 2 and converged
            if self._search and s.align_step == 0:
                self._search_step(context, state, new, X_WG, t)
        elif s.phase == PLACE and p.servo_place:
            # Seated: the descent has stalled on contact, below the servo's hover.
            z = X_WG.translation()[2]
            descended = s.X_WG_servoed.translation()[2] - z > 0.5 * p.align_height
            advance = (descended and s.z_previous is not None
                       and s.z_previous - z < p.stall_speed * p.period)
            new.z_previous = z
        elif s.phase == PLACE:
            # Seated: the held shell, placed by the tool's kinematics and the grasp measured at the lift, is at
            # (or, pressed, below) its seat height on the phone. Cameras may not see it there: on the phone its
            # outline merges with the phone's.
            X_WS_held = X_WG @ s.X_SG_held.inverse()
            X_PS = self._X_WP_port.Eval(context).inverse() @ X_WS_held
            advance = X_PS.translation()[2] - self._X_PS_seated.translation()[2] < p.seat_tol
        elif s.phase == RELEASE:
            advance = elapsed >= p.release_dwell
        else:
            advance = reached
        fault = self._carrying_fault(context, s, t)
        if fault:
            new.phase, new.failure = FAILED, fault
        elif advance:
            if s.phase == (SEAL if p.grasp_at_seal else LIFT):
                if self._X_WS_valid_port.Eval(context)[0] > 0.5:
                    new.X_SG_held = self._X_WS_port.Eval(context).inverse() @ X_WG
                else:  # the servo took the cup to the shell unseen by the estimate: assume the nominal grasp
                    new.X_SG_held = X_SG_GRASP
                    new.notes = s.notes + ((t, f"{PHASES[s.phase]}: the shell's pose was never estimated; the "
                                               "place assumes the nominal grasp"),)
            if s.phase == ALIGN:
                new.X_WG_servoed = RigidTransform(X_WG)
            if s.phase == APPROACH:
                new.X_WG_approached = RigidTransform(X_WG)
            if s.phase in (DESCEND, PLACE):
                new.X_WG_contact = RigidTransform(X_WG)
            new.phase = s.phase + 1
        elif elapsed > p.timeout:
            new.phase, new.failure = FAILED, f"{PHASES[s.phase]} timed out after {p.timeout} s"
        if new.phase != s.phase:
            new.t_start = t
            new.log = s.log + ((PHASES[new.phase], t),)
            state.get_mutable_abstract_state(self._X_WGd_index).set_value(self._target(context, new))
        state.get_mutable_abstract_state(self._state_index).set_value(new)

    def _calc_command(self, context, output):
        output.set_value(context.get_abstract_state(self._X_WGd_index).get_value())

    def _calc_suction(self, context, output: BasicVector):
        phase = self._state(context).phase
        output.SetFromVector([1.0 if DESCEND <= phase <= PLACE else 0.0])

    def _calc_servo(self, context, output: BasicVector):
        p, phase = self.params, self._state(context).phase
        if p.servo_place and phase == ALIGN:
            s = self._state(context)
            mode = ServoMode.OFF if s.searching else ServoMode.PROBE if s.align_step == 1 else ServoMode.PLACE
        elif p.servo_pick and phase == APPROACH and self._state(context).refining:
            mode = ServoMode.PICK_PROBE if self._state(context).pick_step == 1 else ServoMode.PICK
        else:
            mode = ServoMode.OFF
        output.SetFromVector([float(mode)])

    def _calc_phase(self, context, output: BasicVector):
        output.SetFromVector([self._state(context).phase])


def _probe_notes(phase: str, step: int, new_step: int, height: float, t: float) -> tuple:
    """The phase log's notes of a probe's steps (:meth:`Supervisor._probe`): its start and its end."""
    if (step, new_step) == (0, 1):
        return ((t, f"{phase}: the servo converged; probe: the tool straight down {1e3 * height:.1f} mm, the "
                    "cameras watching"),)
    if (step, new_step) == (1, 2):
        return ((t, f"{phase}: probe done; the servo again"),)
    return ()
