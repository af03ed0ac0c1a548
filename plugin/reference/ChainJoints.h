// Elastic joints of a chain of spheres (thesis eqs. 3.12-3.22, 4.2; PART2_SPEC 1.7, 1.8 and
// section 6), for the compiled chain step: a port of openmm_fibre/chain/shape.py (the rebuild from
// joint rotations and its Jacobian) and openmm_fibre/chain/joints.py (the thesis's quasi-static
// lesser-moment rule and the consistent implicit joint step). The conventions are those of the
// Python modules: beads x[0..NE), joint j at bead j+1 linking connectors j and j+1, rotation
// vectors rho[0..NE-2) in the lab frame taking connector j's direction to connector j+1's, and the
// rebuild anchored at the middle connector (NE - 2) / 2 with the bead centroid held.
#ifndef FIBRE_CHAIN_JOINTS_H_
#define FIBRE_CHAIN_JOINTS_H_

#include "openmm/Vec3.h"

namespace FibrePlugin {
namespace chain {

// The beads (out[0..NE)) of the chain whose anchored (middle) connector points along dMid (any
// length > 0), with joint rotations rho, connector length b and centroid com
// (chain.shape.chain_from_rotations).
void chainFromRotations(const OpenMM::Vec3& dMid, const OpenMM::Vec3* rho, int ne, double b,
                        const OpenMM::Vec3& com, OpenMM::Vec3* out);

// The static response of the joints to the loads F on the beads x, by the thesis's lesser-moment
// rule (3.21) with k_b, k_t > 0 and no equilibrium bend (chain.joints.quasi_static_rotations).
void quasiStaticRotations(const OpenMM::Vec3* x, const OpenMM::Vec3* F, int ne, double kb, double kt,
                          OpenMM::Vec3* rho);

// One implicit-Euler step of the joint rotations rho (updated in place) of the chain x that rho
// describes, under the torque-free part of the loads F, with bead drag zeta over dt
// (chain.joints.implicit_joint_step):
//   (J^T zeta J / dt + K_s) drho = J^T F' - K_s rho.
// Well-conditioned systems are solved by Cholesky, the rest by a minimum-norm eigen solve that
// drops eigenvalues below 1e-12 of the largest (the least squares of NumPy's lstsq).
void implicitJointStep(const OpenMM::Vec3* x, OpenMM::Vec3* rho, const OpenMM::Vec3* F, int ne, double kb,
                       double kt, double zeta, double dt);

// The smallest rotation taking the unit vector a to the unit vector b, row-major.
void rotationBetween(const OpenMM::Vec3& a, const OpenMM::Vec3& b, double out[9]);

} // namespace chain
} // namespace FibrePlugin

#endif
