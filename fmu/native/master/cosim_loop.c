/* cosim_loop.c: the stepping loop of a minimal FMI 2.0 co-simulation master, in C.
 *
 * The coupled run of harness/bench_native.py without Python in the loop: the caller instantiates
 * and initializes both FMUs (any FMI 2.0 Co-Simulation binaries: native or pythonfmu), passes their
 * fmi2GetReal/fmi2SetReal/fmi2DoStep entry points and components, and this loop steps them on the
 * grid t = i h, as any FMI tool's master would:
 *   rec[i] <- athlete outputs (the bed's six inputs first, then the state), bed inputs <- rec[i][0:6],
 *   inputs[i][6:9] <- bed reaction, athlete inputs <- inputs[i] (torques prefilled), doStep both.
 * Returns the number of steps done (fewer than n when an FMU returned a status other than fmi2OK).
 */
#include <stddef.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2Component component;
} Slave;

long cosim_loop(const Slave *athlete, const Slave *bed, const fmi2ValueReference *vr_rec, size_t n_rec,
                const fmi2ValueReference *vr_bed_in, const fmi2ValueReference *vr_bed_out,
                const fmi2ValueReference *vr_athlete_in, double h, long n, double *rec, double *inputs)
{
    for (long i = 0; i < n; i++) {
        const double t = (double)i * h;
        double *row = rec + i * (long)n_rec, *in = inputs + i * 9;
        int s = athlete->get_real(athlete->component, vr_rec, n_rec, row);
        s |= bed->set_real(bed->component, vr_bed_in, 6, row);
        s |= bed->get_real(bed->component, vr_bed_out, 3, in + 6);
        s |= athlete->set_real(athlete->component, vr_athlete_in, 9, in);
        s |= bed->do_step(bed->component, t, h, fmi2True);
        s |= athlete->do_step(athlete->component, t, h, fmi2True);
        if (s != fmi2OK) return i;
    }
    return n;
}
