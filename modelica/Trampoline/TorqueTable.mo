within Trampoline;
block TorqueTable "Joint torques from a time table, piecewise linear and held constant outside it"
  // A stand-in for Modelica.Blocks.Sources.CombiTimeTable(smoothness = LinearSegments,
  // extrapolation = HoldLastPoint) with 6 output columns, since the Modelica Standard Library is
  // not available to the compiler we test with. Columns: time [s], then tau_hip, tau_knee,
  // tau_ankle, tau_shoulder, tau_elbow, tau_neck [N.m] (the Athlete's inputs, same signs).
  import Trampoline.Units;
  parameter Real table[:, 7] = [0, 0, 0, 0, 0, 0, 0; 1, 0, 0, 0, 0, 0, 0] "Rows {time [s], tau_hip, tau_knee, tau_ankle, tau_shoulder, tau_elbow, tau_neck [N.m]}, strictly increasing time";
  parameter Boolean uniform = false "true: rows equally spaced in time, looked up by index (Functions.interpolateUniform) instead of a pass over the rows";
  output Units.Torque tau_hip "hip torque (trunk-thigh), counter-clockwise on the distal segment";
  output Units.Torque tau_knee "knee torque (thigh-shank), counter-clockwise on the distal segment";
  output Units.Torque tau_ankle "ankle torque (shank-foot), counter-clockwise on the distal segment";
  output Units.Torque tau_shoulder "shoulder torque (trunk-upper arm), counter-clockwise on the distal segment";
  output Units.Torque tau_elbow "elbow torque (upper arm-forearm), counter-clockwise on the distal segment";
  output Units.Torque tau_neck "neck torque (trunk-head), counter-clockwise on the distal segment";
equation
  tau_hip = if uniform then Functions.interpolateUniform(table, 2, time) else Functions.interpolateTable(table, 2, time);
  tau_knee = if uniform then Functions.interpolateUniform(table, 3, time) else Functions.interpolateTable(table, 3, time);
  tau_ankle = if uniform then Functions.interpolateUniform(table, 4, time) else Functions.interpolateTable(table, 4, time);
  tau_shoulder = if uniform then Functions.interpolateUniform(table, 5, time) else Functions.interpolateTable(table, 5, time);
  tau_elbow = if uniform then Functions.interpolateUniform(table, 6, time) else Functions.interpolateTable(table, 6, time);
  tau_neck = if uniform then Functions.interpolateUniform(table, 7, time) else Functions.interpolateTable(table, 7, time);
end TorqueTable;
