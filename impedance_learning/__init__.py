"""On-line learning of robot arm impedance with neural networks (PCN, VCN, FCN, EIN), as a ROS 2 package."""

__version__ = "0.1.0"
