"""On-line learning of robot arm impedance with neural networks (PCN, VCN, FCN, EIN), as a ROS 2 package."""

from impedance_learning.portable import pin_numeric_kernels

__version__ = "0.1.0"

# before numpy loads (this package's first import): the same BLAS kernels on every x86-64 CPU (portable.py)
pin_numeric_kernels()
