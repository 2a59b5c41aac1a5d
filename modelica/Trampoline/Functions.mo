within Trampoline;
package Functions "Small functions used by the models"
  function wrapAngle "Wrap an angle to (-pi, pi]"
    input Units.Angle theta "Angle to wrap [rad]";
    output Units.Angle wrapped "Same direction, in (-pi, pi] [rad]";
  algorithm
    wrapped := Trampoline.pi - mod(Trampoline.pi - theta, 2 * Trampoline.pi);
  end wrapAngle;

  function interpolateTable "Piecewise-linear interpolation in one column of a table, held constant outside it"
    // A stand-in for Modelica.Blocks.Tables.CombiTimeTable (smoothness = LinearSegments,
    // extrapolation = HoldLastPoint), which needs the Modelica Standard Library. Written with a
    // for-loop because rumoca 0.10 supports no while-loop in functions.
    input Real table[:, :] "Rows {t, y1, y2, ...}, strictly increasing t in column 1";
    input Integer column "Column to interpolate (2 ... size(table, 2))";
    input Real t "Abscissa, usually time [s]";
    output Real y "Interpolated value of the column";
  algorithm
    y := table[1, column];
    for i in 1:size(table, 1) - 1 loop
      if t > table[i, 1] then
        y := table[i, column] + (table[i + 1, column] - table[i, column]) * (min(t, table[i + 1, 1]) - table[i, 1]) / (table[i + 1, 1] - table[i, 1]);
      end if;
    end for;
  end interpolateTable;
end Functions;
