"""SNK (Shape Non-rigid Kinematics, NeurIPS 2023) as a library; knows nothing about datasets."""
