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

  function interpolateUniform "Piecewise-linear interpolation in one column of a table with equally spaced times, held constant outside it"
    // The same values as interpolateTable for a table whose rows are equally spaced in time, found
    // by index arithmetic instead of a pass over the rows (the cost of interpolateTable grows with
    // the rows and is evaluated at every solver stage; a 1 ms table of a 1 s flight has ~1000).
    input Real table[:, :] "Rows {t, y1, y2, ...}, t equally spaced and strictly increasing in column 1";
    input Integer column "Column to interpolate (2 ... size(table, 2))";
    input Real t "Abscissa, usually time [s]";
    output Real y "Interpolated value of the column";
  protected
    Integer n = size(table, 1) "number of rows";
    Real s "position in steps from the first row";
    Integer i "row at the start of the interval holding t";
  algorithm
    s := (t - table[1, 1]) / (table[n, 1] - table[1, 1]) * (n - 1);
    i := min(max(integer(floor(s)) + 1, 1), n - 1);
    y := table[i, column] + (table[i + 1, column] - table[i, column]) * (min(max(t, table[i, 1]), table[i + 1, 1]) - table[i, 1]) / (table[i + 1, 1] - table[i, 1]);
  end interpolateUniform;
end Functions;
