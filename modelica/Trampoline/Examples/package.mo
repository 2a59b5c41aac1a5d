within Trampoline;
package Examples "Simulation experiments: flight, drop onto the bed, the reference back somersault in pike"
end Examples;
