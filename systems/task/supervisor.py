"""Supervisor: the task's phases, a list of them (pick the back shell, place it on the phone)."""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.systems.servo.servo_inputs import ServoMode
from eyehand.vision import parts
from eyehand.vision.se3 import rotation_log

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


# What a phase commands: the tool pose X_WG* (RigidTransform), computed when the phase begins (or, for a phase
# that follows the believed poses, at every update), from a view of the supervisor's inputs and state.
@dc.dataclass(frozen=True)
class Hold:
    """The tool where it is."""

    def __call__(self, now: "_Now") -> RigidTransform:
        return now.X_WG


@dc.dataclass(frozen=True)
class Keep:
    """The pose command as it is (a servo drives the tool meanwhile)."""

    def __call__(self, now: "_Now") -> RigidTransform:
        return now.command


@dc.dataclass(frozen=True)
class AtGrasp:
    """``height`` (m) above the grasp of the shell where it is believed to be, X_WS X_SG_GRASP."""

    height: float

    def __call__(self, now: "_Now") -> RigidTransform:
        return _up(now.X_WS @ X_SG_GRASP, self.height)


@dc.dataclass(frozen=True)
class AtSeat:
    """``height`` (m) above the tool pose that seats the held shell on the phone where it is believed to be,
    X_WP X_PS_seated X_SG_held, moved by the transfer offset along the tool's x and y when ``offset``."""

    height: float
    offset: bool = False

    def __call__(self, now: "_Now") -> RigidTransform:
        X_WG = _up(now.X_WP @ now.X_PS_seated @ (now.s.X_SG_held or X_SG_GRASP), self.height)
        if self.offset:
            d = X_WG.rotation().matrix()[:, :2] @ np.asarray(now.params.transfer_offset, float)
            X_WG.set_translation(X_WG.translation() + [d[0], d[1], 0.0])
        return X_WG


@dc.dataclass(frozen=True)
class From:
    """``height`` (m) above the tool pose recorded at the end of an earlier phase (``record``)."""

    record: str
    height: float

    def __call__(self, now: "_Now") -> RigidTransform:
        return _up(dict(now.s.records)[self.record], self.height)


@dc.dataclass(frozen=True)
class Down:
    """Straight down by ``depth`` (m) from where the tool is (a probe, the cameras watching)."""

    depth: float

    def __call__(self, now: "_Now") -> RigidTransform:
        return _up(now.X_WG, -self.depth)


# When a phase is done, from the same view; a condition that needs a memory (since when the cup has been sealed,
# the probe at its depth, the tool's last height) keeps it in the state being updated, ``now.new``.
@dc.dataclass(frozen=True)
class Looked:
    """``look_time`` has passed: the first estimates are in."""

    def __call__(self, now: "_Now") -> bool:
        return now.t >= now.params.look_time


@dc.dataclass(frozen=True)
class Reached:
    """The tool within tolerance of the phase's target (reach_tol, or align_tol for a fine phase)."""

    def __call__(self, now: "_Now") -> bool:
        return now.reached


@dc.dataclass(frozen=True)
class Sealed:
    """The cup sealed."""

    def __call__(self, now: "_Now") -> bool:
        return now.sealed


@dc.dataclass(frozen=True)
class SealedFor:
    """The cup sealed for ``seal_dwell`` s without a break."""

    def __call__(self, now: "_Now") -> bool:
        if not now.sealed:
            now.new.t_sealed = None
        elif now.new.t_sealed is None:
            now.new.t_sealed = now.t
        return now.new.t_sealed is not None and now.t - now.new.t_sealed >= now.params.seal_dwell


@dc.dataclass(frozen=True)
class Converged:
    """The servo says it converged (its ``servo_converged`` input)."""

    def __call__(self, now: "_Now") -> bool:
        return now.converged


@dc.dataclass(frozen=True)
class Probed:
    """The tool within align_tol of the probe's depth, then still for ``probe_dwell`` s."""

    def __call__(self, now: "_Now") -> bool:
        if now.new.t_reached is None and now.err_m < now.params.align_tol:
            now.new.t_reached = now.t
        return now.new.t_reached is not None and now.t - now.new.t_reached >= now.params.probe_dwell


@dc.dataclass(frozen=True)
class Seated:
    """The held shell, placed by the tool's kinematics and the grasp measured, at (or, pressed, below) its seat
    height on the phone (cameras may not see it there: on the phone its outline merges with the phone's)."""

    def __call__(self, now: "_Now") -> bool:
        X_PS = now.X_WP.inverse() @ now.X_WG @ now.s.X_SG_held.inverse()
        return X_PS.translation()[2] - now.X_PS_seated.translation()[2] < now.params.seat_tol


@dc.dataclass(frozen=True)
class Stalled:
    """The descent stopped on contact (slower than ``stall_speed``) after at least half of ``hover`` (m) down
    from the pose recorded as ``record``."""

    record: str
    hover: float

    def __call__(self, now: "_Now") -> bool:
        z, p = now.X_WG.translation()[2], now.params
        descended = dict(now.s.records)[self.record].translation()[2] - z > 0.5 * self.hover
        now.new.z_previous = z
        return descended and now.s.z_previous is not None and now.s.z_previous - z < p.stall_speed * p.period


@dc.dataclass(frozen=True)
class Elapsed:
    """``release_dwell`` s in the phase."""

    def __call__(self, now: "_Now") -> bool:
        return now.t - now.s.t_start >= now.params.release_dwell


@dc.dataclass(frozen=True)
class Phase:
    """One step of the task: its name in the phase log, the tool pose it commands, when it is done, the servo
    it enables, and what it needs and does besides.

    Attributes:
        name: distinct within the task; the phase log's entry.
        target: the tool pose commanded (one of Hold, Keep, AtGrasp, AtSeat, From, Down), computed when the phase
            begins, or at every update with ``follow``.
        done: when the phase ends (one of Looked, Reached, Sealed, SealedFor, Converged, Probed, Seated, Stalled,
            Elapsed); None for the terminal phases.
        servo: the ServoMode on ``servo_enable`` (PLACE and PICK also set ``twist_active``: the servo's twist
            drives the tool).
        suction: the suction command.
        carrying: the shell is carried: a dropped shell or a weak pull fails the task at once.
        needs: "shell" or "phone": the phase moves towards that part's believed pose, so it holds still until
            the part has been seen.
        follow: the target follows the believed poses at every update.
        fine: "reached" within align_tol and align_tol_deg (else reach_tol, reach_tol_deg).
        record: the tool pose at the phase's end is kept under this name (for later phases' targets).
        grasp: the grasp X_SG actually held is measured at the phase's end.
        search: while the servo has nothing to steer on, search for its target (see the class docstring).
        group: the task step it belongs to (a servo's and its probe's phases share the place's "align").
    """

    name: str
    target: object
    done: object | None
    servo: ServoMode = ServoMode.OFF
    suction: bool = False
    carrying: bool = False
    needs: str = ""
    follow: bool = False
    fine: bool = False
    record: str = ""
    grasp: bool = False
    search: bool = False
    group: str = ""


def assemble_phases(p: SupervisorParams) -> list[Phase]:
    """The phases of the pick and place that ``p`` describes, in order, then "done" and "failed"."""
    phases = [Phase("look", Hold(), Looked(), group="approach")]
    carry = dict(suction=True, carrying=True)
    if p.servo_pick:
        if not p.servo_pick_from_look:  # open loop to the believed approach pose first (the cup comes into view)
            phases.append(Phase("approach", AtGrasp(p.approach_height), Reached(), needs="shell", follow=True,
                                group="approach"))
        servo = dict(target=Keep(), done=Converged(), servo=ServoMode.PICK, group="approach")
        if p.pick_probe_height > 0:
            phases += [Phase("approach servo above", **servo),
                       Phase("approach probe", Down(p.pick_probe_height), Probed(), servo=ServoMode.PICK_PROBE,
                             group="approach")]
        phases.append(Phase("approach servo", **servo, record="approached"))
        # Straight down from where the approach servo left the tool until the cup seals (the servo's depth comes
        # through the believed calibration, so the descent goes up to servo_overtravel further).
        phases += [Phase("descend", From("approached", -(p.approach_height + p.servo_overtravel)), Sealed(),
                         suction=True, record="contact", group="descend"),
                   Phase("seal", From("contact", -p.press_depth), SealedFor(), suction=True, grasp=p.grasp_at_seal,
                         group="seal"),
                   Phase("lift", From("contact", p.lift_height), Reached(), **carry, grasp=not p.grasp_at_seal,
                         group="lift")]
    else:
        phases += [Phase("approach", AtGrasp(p.approach_height), Reached(), needs="shell", follow=True,
                         group="approach"),
                   Phase("descend", AtGrasp(-p.press_depth), Sealed(), suction=True, group="descend"),
                   Phase("seal", AtGrasp(-p.press_depth), SealedFor(), suction=True, grasp=p.grasp_at_seal,
                         group="seal"),
                   Phase("lift", AtGrasp(p.lift_height), Reached(), **carry, grasp=not p.grasp_at_seal,
                         group="lift")]
    phases.append(Phase("transfer", AtSeat(p.transfer_height, offset=True), Reached(), **carry, needs="phone",
                        group="transfer"))
    if p.servo_place:
        search = p.search_step > 0 and np.linalg.norm(np.asarray(p.transfer_offset, float)) > 0
        phases += [Phase("align above", AtSeat(p.align_height), Converged(), ServoMode.PLACE, **carry, search=search,
                         group="align"),
                   Phase("probe", Down(p.probe_height), Probed(), ServoMode.PROBE, **carry, group="align"),
                   Phase("align", Keep(), Converged(), ServoMode.PLACE, **carry, record="servoed", group="align"),
                   # Straight down from where the servo left the tool until the shell stops on its seat.
                   Phase("place", From("servoed", -(p.align_height + p.place_overtravel)),
                         Stalled("servoed", p.align_height), **carry, record="contact", group="place"),
                   Phase("release", From("contact", -p.place_press_depth), Elapsed(), group="release"),
                   Phase("retreat", From("contact", p.retreat_height), Reached(), group="retreat")]
    else:
        phases += [Phase("align", AtSeat(p.align_height), Reached(), **carry, fine=True, group="align"),
                   Phase("place", AtSeat(-p.place_press_depth), Seated(), **carry, group="place"),
                   Phase("release", AtSeat(-p.place_press_depth), Elapsed(), group="release"),
                   Phase("retreat", AtSeat(p.retreat_height), Reached(), group="retreat")]
    return phases + [Phase("done", Hold(), None, group="done"), Phase("failed", Hold(), None, group="failed")]


@dc.dataclass
class _State:
    phase: int = 0  # index into the Supervisor's phases
    t_start: float = 0.0
    log: tuple = ()  # ((phase name, start time (s)), ...)
    records: tuple = ()  # ((record name, the tool pose at the end of the phase that records it), ...)
    X_SG_held: RigidTransform | None = None  # the grasp measured (Phase.grasp)
    z_previous: float | None = None  # the tool's height at the previous update (a Stalled phase)
    t_reached: float | None = None  # when a probe reached its depth
    t_sealed: float | None = None
    searched: int = 0  # how many search steps the align phase has taken
    X_WG_search0: RigidTransform | None = None  # where the search started (the transfer's end)
    searching: bool = False  # a search step under way (pose control; the servo off)
    t_lost: float | None = None  # since when the place servo has had nothing to steer on
    t_seen: float | None = None  # since when it has had something (after a search step)
    found: bool = False  # the search found the servo's target
    waiting: str = ""  # what the phase holds still for (a part never seen), "" when it is not waiting
    notes: tuple = ()  # ((time (s), text), ...): what the phases did unusually
    failure: str = ""


@dc.dataclass
class _Now:
    """What a phase's target and done condition see at an update: the inputs, the state before (``s``) and as
    it is being updated (``new``), and the tool's error to the present command."""

    sup: "Supervisor"
    context: object
    s: _State
    new: _State
    t: float
    command: RigidTransform
    reached: bool = False
    sealed: bool = False
    err_m: float = 0.0

    @property
    def params(self) -> SupervisorParams:
        return self.sup.params

    @property
    def X_PS_seated(self) -> RigidTransform:
        return self.sup._X_PS_seated

    @property
    def X_WG(self) -> RigidTransform:
        return self.sup._X_WG_port.Eval(self.context)

    @property
    def X_WS(self) -> RigidTransform:
        return self.sup._X_WS_port.Eval(self.context)

    @property
    def X_WP(self) -> RigidTransform:
        return self.sup._X_WP_port.Eval(self.context)

    @property
    def converged(self) -> bool:
        return self.sup._converged_port.Eval(self.context)[0] > 0.5


def _up(X: RigidTransform, h: float) -> RigidTransform:
    return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, h])


class Supervisor(LeafSystem):
    """Runs the task as a list of phases (:func:`assemble_phases`): pick the shell, place it on the phone.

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

    Each phase (:class:`Phase`) has a name, a target (the tool pose it commands, computed when it begins, or at
    every update for the approach, which follows the shell's estimate), a done condition, the servo mode it
    enables and the suction it commands. Every ``params.period`` s the present phase's done condition is
    checked; when it holds the next phase begins, its start logged under its own name (``phase_log(context)``:
    each phase entered with its start time, s; ``phase`` is the index into ``phases``, ``phase_names`` their
    names). A phase lasting longer than ``timeout`` moves to "failed", and the tool then holds still. The task:

    - "look": the tool holds still for ``look_time`` while the first estimates arrive;
    - "approach" above the believed grasp, "descend" until the cup seals, "seal" (sealed for ``seal_dwell``),
      "lift": the grasp X_SG actually obtained is measured at the end of the lift (or, with ``grasp_at_seal``,
      of the seal, the shell still where a single look saw it);
    - "transfer" above the believed seat (``transfer_offset`` along the tool's x and y), "align" at
      ``align_height``, "place" until the held shell (the tool pose times the inverse of the grasp measured) is
      within ``seat_tol`` of its seat height or below it, "release" for ``release_dwell``, "retreat"; the place
      target is X_WG = X_WP X_PS_seated X_SG_held, so a grasp offset does not become a placement error;
    - with ``servo_pick`` the open-loop approach (none with ``servo_pick_from_look``) is followed by the pick's
      servo, "approach servo" (``servo_enable`` 2, done when ``servo_converged``); with ``pick_probe_height`` > 0
      first "approach servo above" (hovering that much higher), then "approach probe" (the tool straight down by
      it under pose control, ``servo_enable`` 4, still for ``probe_dwell`` at its depth) in which the servo
      measures the world's vertical in its own view; "descend", "seal" and "lift" then move from where the servo
      left the tool, the descent up to ``servo_overtravel`` past the expected contact;
    - with ``servo_place`` the align is the place servo (``servo_enable`` 1) in three phases: "align above"
      (``probe_height`` above the hover), "probe" (straight down by it, ``servo_enable`` 3, still for
      ``probe_dwell``: the servo measures how the marks move in the images per metre of height), "align" (to the
      hover ``align_height`` above the seat); "place" then moves straight down from where the servo left the tool
      until the descent stalls on the seat (slower than ``stall_speed`` after at least half the hover); release
      and retreat start from that contact pose.

    ``twist_active`` is 1 while a servo drives the tool (``servo_enable`` 1 or 2). ``X_WS_valid`` and
    ``X_WP_valid`` are 1 once the part's believed pose has been measured. A phase that moves towards a part never
    seen (the open-loop approach to the shell, the transfer to the phone) holds the tool still until it is, and
    fails with that reason when it times out; a grasp measured when the shell's pose was never estimated (a servo
    took the cup to it) is the nominal X_SG_GRASP. While the shell is carried (lift to place) a dropped shell or a
    pull under ``min_pull`` fails the task at once, the tool held still. ``notes(context)`` lists each unusual
    event with its time.

    The believed seat can be some 30 mm off under a wrong calibration (10 mm and 3 deg of hand-eye error at 0.4
    m): when the place servo then has nothing to steer on in "align above" (``servo_lost``: the carried shell
    covers the phone's dots, or they lie out of view) for ``search_dwell``, the tool searches along the transfer
    offset's line under pose control (``servo_enable`` 0), ``search_step`` back from where the transfer ended,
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
        self.phases = assemble_phases(self.params)
        self.phase_names = [phase.name for phase in self.phases]
        self._done, self._failed = self.phase_names.index("done"), self.phase_names.index("failed")
        self._search = any(phase.search for phase in self.phases)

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
                [1.0 if self._servo_port.Eval(context)[0] in (ServoMode.PLACE, ServoMode.PICK) else 0.0]),
            prerequisites_of_calc=ticket)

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
        return self.phase_names[self._state(context).phase]

    # Implementation.
    def _state(self, context) -> _State:
        return context.get_abstract_state(self._state_index).get_value()

    def _initialize(self, context, state):
        t = context.get_time()
        s = _State(phase=0, t_start=t, log=((self.phase_names[0], t),))
        state.get_mutable_abstract_state(self._state_index).set_value(s)
        # Hold still until the first periodic update: the pose estimates may not be ready at initialisation.
        state.get_mutable_abstract_state(self._X_WGd_index).set_value(RigidTransform(self._X_WG_port.Eval(context)))

    def _search_step(self, context, state, new: _State, X_WG: RigidTransform, t: float) -> None:
        """The align phase's search (see the class docstring): updates ``new`` and, for a step, the command."""
        p = self.params
        name = self.phase_names[new.phase]
        if not self._lost_port.Eval(context)[0] > 0.5:
            new.t_lost = None
            new.t_seen = new.t_seen if new.t_seen is not None else t
            if new.searched and not new.found and t - new.t_seen >= p.search_dwell:
                new.found, new.t_start = True, t  # the servo has the phase's whole time again
                new.notes = new.notes + ((t, f"{name}: the search found the servo's target"),)
            return
        new.t_seen = None
        new.t_lost = new.t_lost if new.t_lost is not None else t
        if t - new.t_lost < p.search_dwell:
            return
        k = new.searched + 1
        distance = (k + 1) // 2 * p.search_step * (1.0 if k % 2 else -1.0)  # back 1, forward 1, back 2, ...
        if abs(distance) > p.search_max + 1e-9:
            searched_mm = 1e3 * (k // 2) * p.search_step
            new.phase = self._failed
            new.failure = (f"{name}: the servo saw nothing to steer on after a search of {searched_mm:.0f} mm "
                           "either way along the transfer's offset")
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
        new.notes = new.notes + ((t, f"{name}: the servo has nothing to steer on; search {k}: the tool "
                                     f"{1e3 * abs(distance):.0f} mm {'back' if distance > 0 else 'forward'} "
                                     "along the transfer's offset"),)

    def _carrying_fault(self, context, s: _State, t: float) -> str:
        """Why the shell, carried in the phase of ``s``, is no longer held safely, or "": the cup unsealed (the
        shell dropped), or its pull under min_pull (a vacuum fault, caught before the shell falls)."""
        if not self.phases[s.phase].carrying:
            return ""
        status, name = self._status_port.Eval(context), self.phase_names[s.phase]
        if status[0] <= 0.5:
            return f"the shell was dropped during {name} at t = {t:.3f} s"
        if status[2] < self.params.min_pull:
            return (f"the suction's pull fell to {status[2]:.2f} N (under min_pull, {self.params.min_pull:g} N) "
                    f"during {name} at t = {t:.3f} s")
        return ""

    def _unseen(self, context, s: _State) -> str:
        """The part whose believed pose the phase of ``s`` would move towards but which has not been seen
        ("the shell", "the phone"), or ""."""
        needs = self.phases[s.phase].needs
        port = {"shell": self._X_WS_valid_port, "phone": self._X_WP_valid_port}.get(needs)
        return f"the {needs}" if port is not None and not port.Eval(context)[0] > 0.5 else ""

    def _target(self, context, s: _State, command: RigidTransform) -> RigidTransform:
        """The tool pose commanded in the phase of ``s`` (``command``: the one commanded until now)."""
        if self._unseen(context, s):
            return self._X_WG_port.Eval(context)  # hold where the tool is until the part is seen
        return self.phases[s.phase].target(_Now(self, context, s, s, context.get_time(), command))

    def _update(self, context, state):
        s = self._state(context)
        if s.phase in (self._done, self._failed):
            return
        t = context.get_time()
        p, phase = self.params, self.phases[s.phase]
        command = state.get_mutable_abstract_state(self._X_WGd_index)
        unseen = self._unseen(context, s)
        if unseen:
            # Never move towards a part that was not seen: hold still until it is, or fail when the phase times
            # out, saying why.
            waiting = f"{unseen} has not been seen"
            new = dc.replace(s, waiting=waiting)
            if s.waiting != waiting:
                new.notes = s.notes + ((t, f"{phase.name}: {waiting}; the tool holds still"),)
            fault = self._carrying_fault(context, s, t)
            if fault or t - s.t_start > p.timeout:
                new.phase = self._failed
                new.failure = fault or f"{phase.name} timed out after {p.timeout} s: {waiting}"
                new.t_start, new.log = t, s.log + (("failed", t),)
                command.set_value(self._target(context, new, command.get_value()))
            state.get_mutable_abstract_state(self._state_index).set_value(new)
            return
        if s.waiting:  # seen now: go on to the phase's target
            s = dc.replace(s, waiting="")
            command.set_value(self._target(context, s, command.get_value()))
        if phase.follow:  # the approach follows the shell's estimate; every other phase keeps its target
            command.set_value(self._target(context, s, command.get_value()))
        X_WGd = command.get_value()
        X_WG = self._X_WG_port.Eval(context)
        err_m = np.linalg.norm(X_WG.translation() - X_WGd.translation())
        err_deg = np.degrees(np.linalg.norm(rotation_log((X_WGd.rotation() @ X_WG.rotation().inverse()).matrix())))
        tol, tol_deg = (p.align_tol, p.align_tol_deg) if phase.fine and not s.searching else (p.reach_tol,
                                                                                              p.reach_tol_deg)
        new = dc.replace(s)
        now = _Now(self, context, s, new, t, X_WGd, reached=err_m < tol and err_deg < tol_deg,
                   sealed=self._status_port.Eval(context)[0] > 0.5, err_m=err_m)
        if phase.search and s.searching:
            advance, new.searching = False, not now.reached  # the step done: the servo again
        else:
            advance = phase.done(now)
            if phase.search and not advance:
                self._search_step(context, state, new, X_WG, t)
        fault = self._carrying_fault(context, s, t)
        if fault:
            new.phase, new.failure = self._failed, fault
        elif advance:
            if phase.grasp:
                if self._X_WS_valid_port.Eval(context)[0] > 0.5:
                    new.X_SG_held = self._X_WS_port.Eval(context).inverse() @ X_WG
                else:  # the servo took the cup to the shell unseen by the estimate: assume the nominal grasp
                    new.X_SG_held = X_SG_GRASP
                    new.notes = s.notes + ((t, f"{phase.name}: the shell's pose was never estimated; the place "
                                               "assumes the nominal grasp"),)
            if phase.record:
                new.records = tuple(r for r in s.records if r[0] != phase.record) + ((phase.record,
                                                                                      RigidTransform(X_WG)),)
            new.phase = s.phase + 1
        elif t - s.t_start > p.timeout:
            new.phase, new.failure = self._failed, f"{phase.name} timed out after {p.timeout} s"
        if new.phase != s.phase:
            new.t_start, new.t_reached = t, None
            new.log = s.log + ((self.phase_names[new.phase], t),)
            command.set_value(self._target(context, new, command.get_value()))
        state.get_mutable_abstract_state(self._state_index).set_value(new)

    def _calc_command(self, context, output):
        output.set_value(context.get_abstract_state(self._X_WGd_index).get_value())

    def _calc_suction(self, context, output: BasicVector):
        output.SetFromVector([1.0 if self.phases[self._state(context).phase].suction else 0.0])

    def _calc_servo(self, context, output: BasicVector):
        s = self._state(context)
        output.SetFromVector([float(ServoMode.OFF if s.searching else self.phases[s.phase].servo)])

    def _calc_phase(self, context, output: BasicVector):
        output.SetFromVector([self._state(context).phase])
