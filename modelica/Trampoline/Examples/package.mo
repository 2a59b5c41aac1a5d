within Trampoline;
package Examples "Simulation experiments: flight, drop onto the bed, coupled somersault"
end Examples;
