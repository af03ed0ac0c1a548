#ifndef FIBRE_WAKE_FORCE_H_
#define FIBRE_WAKE_FORCE_H_

// The Oseen wake (Joung 2003, eqs. 3.7-3.8, 5.6-5.8) as a drag force: on subunit n,
//     F_n = zeta_n V'_n,   V'_n = sum_m Omega(r_n - r_m) . q_m,
//     Omega(r) = (I + r r / |r|^2) / (8 pi eta |r|),   zeta_n = 6 pi eta a_n,
// so that a drag law zeta (v - u - F / zeta) sees the wake velocity V' added to the imposed flow.
// The point-force strengths q_m are read from the Context's velocity array: an integrator loads
// them there (the forces of the previous step, with the sign convention it chooses), evaluates
// this force, and restores the velocities. In a periodic box each subunit sees (2L + 1)^3 copies
// of every subunit, arranged around the copy nearest to it (L = layers; the thesis's window of
// influence with one layer of image cells, a 3x3x3 lattice); the subunit's own images count, the
// subunit itself does not. Subunits of the same particle (in the same image) are included unless
// excluded. A window of influence (setWindow, thesis section 3.3.5, Fig. 3.12) keeps only the
// copies within that centre distance of the subunit (a sphere around it, in free space too);
// 0 (the default) keeps every copy of the lattice. No energy.

#include "openmm/Force.h"
#include <string>
#include <vector>

namespace FibrePlugin {

class FibreWakeForce : public OpenMM::Force {
public:
    explicit FibreWakeForce(double viscosity);
    int addParticle(int body, double radius);
    int getNumParticles() const { return (int) bodies.size(); }
    void getParticleParameters(int index, int& body, double& radius) const;
    double getViscosity() const { return viscosity; }
    void setLayers(int value);
    int getLayers() const { return layers; }
    void setExcludeSameBody(bool value) { excludeSameBody = value; }
    // Window of influence: the largest centre distance a copy contributes from (> 0), or 0 for none.
    void setWindow(double radius);
    double getWindow() const { return window; }
    bool getExcludeSameBody() const { return excludeSameBody; }
    void setUsesPeriodicBoundaryConditions(bool periodic) { usePeriodic = periodic; }
    bool usesPeriodicBoundaryConditions() const override { return usePeriodic; }
    // A Context parameter the force does not read; flipping it makes OpenMM recompute forces.
    static std::string SolvePass() { return "wake_solve_pass"; }
protected:
    OpenMM::ForceImpl* createImpl() const override;
private:
    double viscosity, window;
    int layers;
    bool excludeSameBody, usePeriodic;
    std::vector<int> bodies;
    std::vector<double> radii;
};

} // namespace FibrePlugin

#endif
