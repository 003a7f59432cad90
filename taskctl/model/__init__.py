"""The robot: robot files and URDF → Pinocchio model, configurations (FK, Jacobians), rotations."""
