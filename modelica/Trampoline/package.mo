within;
package Trampoline "Planar 9-DOF trampolinist and weightless trampoline bed (Blajer and Czaplicki 2001, J. Biomech. 34:1619-1629)"
  // The same models as the Athlete and Bed FMUs of this repository (see ../../shared/DESIGN.md):
  // coordinates q = {x_hip, y_hip, phi_trunk, phi_thigh, phi_shank, phi_foot, phi_upper_arm,
  // phi_forearm, phi_head}; x forward, y up; angles absolute from the downward vertical,
  // counter-clockwise positive; a segment points from its proximal joint along
  // e(phi) = {sin(phi), -cos(phi)}. The package uses no library: the SI types it needs are in
  // Trampoline.Units (the Modelica Standard Library is not available to the compiler we test with).
  constant Real pi = 3.14159265358979323846 "Ratio of a circle's circumference to its diameter";
  annotation (Documentation(info = "<html><p>See modelica/README.md.</p></html>"));
end Trampoline;
