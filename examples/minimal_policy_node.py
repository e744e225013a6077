"""A gyre policy as a plain ROS 2 node: odom, goal and local flow in, a Twist out."""
import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

from gyre_agent.policy import Policy


class MinimalPolicy(Node):
    def __init__(self):
        super().__init__('minimal_policy')
        self.policy = Policy.load('velocity.pt')  # observes (d_x, d_y, v_x, v_y)
        self.goal = self.flow = None
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(PoseStamped, 'goal_pose', self.on_goal, latched)
        self.create_subscription(Vector3Stamped, 'flow/velocity', self.on_flow, 50)
        self.create_subscription(Odometry, 'odom', self.on_odom, 50)
        self.publisher = self.create_publisher(Twist, 'cmd_vel', 50)

    def on_goal(self, msg):
        self.goal = np.array([msg.pose.position.x, msg.pose.position.y])

    def on_flow(self, msg):
        self.flow = np.array([msg.vector.x, msg.vector.y])

    def on_odom(self, msg):  # the simulator sends the flow reading of a step before its odom
        if self.goal is None or self.flow is None:
            return
        position = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])
        u = self.policy.act(np.concatenate([position - self.goal, self.flow]))[0]
        twist = Twist()
        twist.linear.x, twist.linear.y = float(u[0]), float(u[1])
        self.publisher.publish(twist)


def main(args=None):
    rclpy.init(args=args)
    node = MinimalPolicy()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
