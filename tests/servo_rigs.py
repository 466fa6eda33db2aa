"""Test rigs: a goal system and the VisualServoController in one Diagram whose ports are named as the servo's
(``X_CO_hat``, ``valid``, ``X_WG``, ... in; ``V_WG_command``, ``error``, ``converged``, ``holding_still`` out), so
that a test can fix the inputs and read the outputs of the whole servo at once."""

from pydrake.systems.framework import DiagramBuilder

from eyehand.systems.servo.point_goal import PointGoal
from eyehand.systems.servo.pose_goal import PoseGoal
from eyehand.systems.servo.visual_servo_controller import VisualServoController
from eyehand.vision.servo.laws import IbvsLaw, PbvsPiLaw


class ServoRig:
    """``goal`` feeding a VisualServoController running ``law``; ``input(name)``, ``output(name)`` are the
    Diagram's ports, ``diagram`` the Diagram to simulate."""

    def __init__(self, goal, law, *, X_GC, period_s, switchable=False, **limits):
        builder = DiagramBuilder()
        goal = builder.AddNamedSystem("goal", goal)
        controller = builder.AddNamedSystem("controller", VisualServoController(
            law, X_GC=X_GC, period_s=period_s, switchable=switchable, **limits))
        builder.Connect(goal.task_output_port(), controller.task_input_port())
        # The goal's estimate and flag, the tool's pose, then the goal's other inputs (the replaced controllers'
        # order).
        names = [goal.get_input_port(i).get_name() for i in range(goal.num_input_ports())]
        for name in names[:2]:
            builder.ExportInput(goal.GetInputPort(name), name)
        builder.ExportInput(controller.X_WG_input_port(), "X_WG")
        for name in names[2:]:
            builder.ExportInput(goal.GetInputPort(name), name)
        if switchable:
            builder.ExportInput(controller.active_input_port(), "active")
        for i in range(controller.num_output_ports()):
            port = controller.get_output_port(i)
            builder.ExportOutput(port, port.get_name())
        self.diagram = builder.Build()

    def input(self, name):
        return self.diagram.GetInputPort(name)

    def output(self, name):
        return self.diagram.GetOutputPort(name)


def pbvs_servo(*, X_CO_desired, X_GC, Kp, Ki, period_s, v_max=0.2, w_max=0.8, goal_input=False, predictor=None,
               **law) -> ServoRig:
    """Seed 001's PBVS-PI: PoseGoal and the PbvsPiLaw (the arguments of the controller it replaced)."""
    return ServoRig(PoseGoal(X_CO_desired=X_CO_desired, goal_input=goal_input),
                    PbvsPiLaw(Kp=Kp, Ki=Ki, period=period_s, v_max=v_max, w_max=w_max, predictor=predictor, **law),
                    X_GC=X_GC, period_s=period_s, switchable=goal_input, v_max=v_max, w_max=w_max)


def point_servo(*, K, dist, X_GC, num_points, points, p_OQ, X_CO_desired, period_s, gain=0.5,
                interaction="current", v_max=0.2, w_max=0.8, tol=0.01) -> ServoRig:
    """The point IBVS: PointGoal and the IbvsLaw."""
    goal = PointGoal(K=K, dist=dist, num_points=num_points, points=points, p_OQ=p_OQ, X_CO_desired=X_CO_desired)
    return ServoRig(goal, IbvsLaw(num_points=goal.num_used, gain=gain, interaction=interaction, tol=tol),
                    X_GC=X_GC, period_s=period_s, v_max=v_max, w_max=w_max)
