"""The io layer: datasets (EuRoC folders and ROS bags), their file formats, validation against
data_specs/, and the Kalibr and mrcal formats. It imports only errors, util, geometry and _core."""
