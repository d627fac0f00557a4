"""What belongs to the robot: its description (arms, mounts, hands, joint limits; ``robot.json``),
the Panda's kinematics, and the arms' collision model. Planning and the simulator both build on
this package; it imports neither.

    from dualgrasp.robot import DEFAULT_ROBOT, load_robot
    robot = load_robot("robot.json")
    robot.arms["left"].T_base_robot      # (4, 4) the left arm's panda_link0 in the base frame
"""

from dualgrasp.robot.description import (DEFAULT_ROBOT, HANDS, ROBOT_SCHEMA, Arm, Robot, load_robot, make_robot,
                                         robot_document, robot_from_dict)

__all__ = ["Arm", "DEFAULT_ROBOT", "HANDS", "ROBOT_SCHEMA", "Robot", "load_robot", "make_robot", "robot_document",
           "robot_from_dict"]
