#ifndef FIBRE_LUBRICATION_FORCE_H_
#define FIBRE_LUBRICATION_FORCE_H_

// Squeeze-film lubrication between subunits of different particles (Joung 2003, eqs. 3.10,
// 5.13-5.14): on subunit i, F_i = -c(h) n (n . (v_i - v_j)), n = (r_i - r_j) / |r_i - r_j|,
// c(h) = 3 pi eta a^2 / max(h, contact_gap) for gaps h = |r_i - r_j| - a_i - a_j <= cutoff_gap,
// a = 2 a_i a_j / (a_i + a_j) (= a for equal subunits), zero beyond the cutoff and between
// subunits of the same particle ("body"). The force depends on the Context's velocities, not
// only on positions, and has no energy.

#include "openmm/Force.h"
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
    // Largest centre distance at which two subunits can interact: 2 max(a) + cutoff gap.
    double getMaxInteractionDistance() const;
    void setUsesPeriodicBoundaryConditions(bool periodic) { usePeriodic = periodic; }
    bool usesPeriodicBoundaryConditions() const override { return usePeriodic; }
protected:
    OpenMM::ForceImpl* createImpl() const override;
private:
    double viscosity, cutoffGap, contactGap;
    bool usePeriodic;
    std::vector<int> bodies;
    std::vector<double> radii;
};

} // namespace FibrePlugin

#endif
