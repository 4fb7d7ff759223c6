"""The blocks every backend shares: formula blocks of one rig (plant, kinematics, sensors,
controller steps) and the numeric evaluation with the firmware's operations. The reference
and the code generator both build on this layer; it imports only config and symbolic."""
