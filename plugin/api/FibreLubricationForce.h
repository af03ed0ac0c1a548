#ifndef FIBRE_LUBRICATION_FORCE_H_
#define FIBRE_LUBRICATION_FORCE_H_

// Squeeze-film lubrication between subunits of different particles (Joung 2003, eqs. 3.10,
// 5.13-5.14): on subunit i, F_i = -c(h) n (n . (v_i - v_j)), n = (r_i - r_j) / |r_i - r_j|,
// c(h) = 3 pi eta a^2 / max(h, contact_gap) for gaps h = |r_i - r_j| - a_i - a_j <= cutoff_gap,
// a = 2 a_i a_j / (a_i + a_j) (= a for equal subunits), zero beyond the cutoff and between
// subunits of the same particle ("body"). The force depends on the Context's velocities, not
// only on positions, and has no energy.
//
// With a flow gradient G (setFlowGradient; G = rate * K, rate the Context parameter named by
// FlowRate()), the Context velocities are read as velocities relative to the imposed flow at each
// subunit's own position, w = v - G x, and the relative velocity of a pair is taken between i and
// the (periodic) image of j actually interacting: v_i - v_j' = w_i - w_j - G (r_j' - r_i). In a
// Lees-Edwards cell this is the sheared image's velocity, whatever the stored coordinates. With
// G = 0 (the default) the velocities are used as they are.

#include "openmm/Context.h"
#include "openmm/Force.h"
#include <string>
#include <vector>

namespace FibrePlugin {

class FibreLubricationForce : public OpenMM::Force {
public:
    FibreLubricationForce(double viscosity, double cutoffGap, double contactGap);
    int addParticle(int body, double radius);
    int getNumParticles() const { return (int) bodies.size(); }
    void getParticleParameters(int index, int& body, double& radius) const;
    void setParticleParameters(int index, int body, double radius);
    double getViscosity() const { return viscosity; }
    double getCutoffGap() const { return cutoffGap; }
    double getContactGap() const { return contactGap; }
    // Shifted form: c(h) = 3 pi eta a^2 (1 / max(h, contact_gap) - 1 / cutoff_gap), continuous
    // (zero) at the cutoff instead of jumping there; the leading 1/h term is unchanged.
    void setShifted(bool value) { shifted = value; }
    bool getShifted() const { return shifted; }
    // Largest centre distance at which two subunits can interact: 2 max(a) + cutoff gap.
    double getMaxInteractionDistance() const;
    // The unit velocity gradient K, row-major, K[3*i+j] = dv_i/dx_j.
    void setFlowGradient(const std::vector<double>& gradient);
    const std::vector<double>& getFlowGradient() const { return gradient; }
    bool usesFlowGradient() const;
    // The Context parameter multiplying K (default 1).
    static std::string FlowRate() { return "lubrication_flow_rate"; }
    // A Context parameter the force does not read: an integrator that changes the velocities
    // and needs this force again at the same positions flips it, which makes OpenMM recompute
    // forces (they are cached until positions or parameters change).
    static std::string SolvePass() { return "lubrication_solve_pass"; }
    // Solve mode (Reference and CPU kernels only). The force then takes the Context velocities as
    // a free velocity b (relative to the flow when a gradient is set), solves
    //     (D + L) w = D b + g,   D = 6 pi eta a_i / alpha  (per subunit),
    // the lubrication-coupled velocity w (L the resistance of the pairs, g the squeeze force of
    // the imposed linear flow, so that the force on the velocities w is -L w + g), and returns
    // the lubrication force at that solution, F = D (w - b). An overdamped integrator then takes
    // v = b + alpha F / (6 pi eta a). alpha is the Context parameter Weight() (default 1; the
    // inertial exponential scheme sets 1 - exp(-dt / tau)). The solve is conjugate gradients
    // from w = b, to a residual below the tolerance times |D b + g|, and at most maxIterations
    // iterations (a 3x3 block-Jacobi preconditioner was measured to need twice the iterations
    // near contacts: it cannot separate an isolated pair's common and relative modes).
    void setSolve(bool value) { solve = value; }
    bool getSolve() const { return solve; }
    void setSolverTolerance(double value);
    double getSolverTolerance() const { return tolerance; }
    void setSolverMaxIterations(int value);
    int getSolverMaxIterations() const { return maxIterations; }
    static std::string Weight() { return "lubrication_weight"; }
    // Crossing mode (Reference and CPU kernels only), while the Context parameter
    // CrossingHorizon() holds a time H > 0: the force adds no forces, and its energy is the
    // earliest time s in (0, H] at which the gap of a pair of different bodies reaches the cutoff
    // gap (entering or leaving) when every subunit moves on a straight line at its Context
    // velocity (relative to the flow when a gradient is set, the image of j then moving with the
    // flow as above), or H when none does. An integrator uses it to end a step where a pair's
    // resistance switches on or off (the thesis form jumps there). 0 (the default) is the
    // ordinary force.
    static std::string CrossingHorizon() { return "lubrication_crossing_horizon"; }
    // The time tau elapsed since the periodic box was set, with a gradient in a periodic box: the
    // force then takes the lattice as carried by the flow, each box vector k + tau rate G k, so
    // that an integrator that moves the box once a step sees the Lees-Edwards images where the
    // flow has taken them at its intermediate stages (Heun's predictor, sub-steps). Reference and
    // CPU exactly; OpenCL/CUDA for simple shear (G k zero but for the y vector). Default 0.
    static std::string Elapsed() { return "lubrication_elapsed"; }
    // How far, as a fraction of L_y, the OpenCL/CUDA neighbour list lets the images move within a
    // step: strain steps up to this (the Python layer refuses larger ones there).
    static double MovingImageMargin() { return 0.05; }
    // Counters of the solves done in a Context since it was made (solve mode; zero otherwise):
    // k = 0 solves, 1 iterations in all, 2 most iterations of one solve, 3 solves that stopped
    // at maxIterations, 4 largest relative residual at the end of a solve.
    double getSolverStatistic(OpenMM::Context& context, int k);
    void setUsesPeriodicBoundaryConditions(bool periodic) { usePeriodic = periodic; }
    bool usesPeriodicBoundaryConditions() const override { return usePeriodic; }
protected:
    OpenMM::ForceImpl* createImpl() const override;
private:
    double viscosity, cutoffGap, contactGap, tolerance;
    bool usePeriodic, shifted, solve;
    int maxIterations;
    std::vector<int> bodies;
    std::vector<double> radii;
    std::vector<double> gradient;
};

} // namespace FibrePlugin

#endif
