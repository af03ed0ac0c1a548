#ifndef FIBRE_STOKES_INTEGRATOR_H_
#define FIBRE_STOKES_INTEGRATOR_H_

// Stokes-drag dynamics of subunits in an imposed flow (Joung 2003, eqs. 5.4, 5.15), as a compiled
// OpenMM integrator: the same equations and schemes as the package's CustomIntegrators
// (openmm_fibre/engines/openmm/integrators.py), which stay the readable reference path.
//
//   overdamped:  dr/dt = u(r) + f / zeta                       (Euler, or Heun's trapezoidal rule)
//   inertial:    m dv/dt = -zeta (v - u(r)) + f                (exponential: the drag relaxation
//                v' = w + (v - w) exp(-dt zeta / m), w = u + f / zeta, then r' = r + dt v')
//
// zeta = 6 pi eta a per subunit. u(r) = rate * u_hat(r): a linear flow K_hat r (setFlowGradient)
// or a tabulated 2D field (setField, OpenMM's Continuous2DFunction spline). Time is physical; one
// step covers |rate| dt strain, kept in getStrain(); getShear() is the signed shear a Lees-Edwards
// cell follows (setLeesEdwardsCell), the box moved inside each step.
//
// Interactions through this plugin's forces, found in the System by their force groups:
// - lubrication (FibreLubricationForce, in its solve mode on Reference and CPU): each velocity
//   evaluation becomes the coupled solve, the velocities handed to the force relative to a linear flow;
// - the Oseen wake (FibreWakeForce): the flow at each subunit gains the wake of the previous
//   step's point forces q = sign zeta (v - u - wake), kept by the integrator (and its checkpoints).
// Every other force is conservative. Kernels: Reference and CPU (plugin/reference), OpenCL and
// CUDA (plugin/common: there the step solves lubrication by conjugate gradients over the force in
// its ordinary mode, as the CustomIntegrator does, since solve mode is Reference/CPU code). On
// Reference and CPU the bond and bending forces this package builds
// (a HarmonicBondForce and CustomCompoundBondForces with the package's two bending expressions)
// are computed inside the step, threaded over bonds, when they are all the forces of their group
// (setFuseBondedForces); otherwise OpenMM computes them.

#include "openmm/Integrator.h"
#include "openmm/Kernel.h"
#include <string>
#include <vector>

namespace FibrePlugin {

class FibreStokesIntegrator : public OpenMM::Integrator {
public:
    enum Scheme { Euler = 0, Heun = 1, Exponential = 2 };
    // strainStep: the strain one step covers (> 0); rate: the flow rate (!= 0), so the step size
    // in time is strainStep / |rate|; viscosity eta > 0.
    FibreStokesIntegrator(double strainStep, double rate, int scheme, double viscosity);
    // One per System particle, in order: the subunit radius a > 0 (drag 6 pi eta a).
    int addParticle(double radius);
    int getNumParticles() const { return (int) radii.size(); }
    double getParticleRadius(int index) const;
    int getScheme() const { return scheme; }
    double getViscosity() const { return viscosity; }
    // The unit velocity gradient K_hat, row-major K[3i+j] = du_i/dx_j.
    void setFlowGradient(const std::vector<double>& k);
    void setFlowGradientComponent(int k, double value);
    const std::vector<double>& getFlowGradient() const { return gradient; }
    // A tabulated 2D field instead: u_hat = (ux(x, y), uy(x, y), 0), nx by ny values on the uniform
    // grid [xmin, xmax] x [ymin, ymax], 0 outside; x wrapped into [x0, x1) when x1 > x0. The values
    // start at 0; setFieldValue sets node k = i + nx j.
    void setField(int nx, int ny, double xmin, double xmax, double ymin, double ymax, double x0, double x1);
    void setFieldValue(int k, double ux, double uy);
    bool usesField() const { return !fieldUx.empty(); }
    void getField(int& nx, int& ny, double& xmin, double& xmax, double& ymin, double& ymax,
                  std::vector<double>& ux, std::vector<double>& uy, double& x0, double& x1) const;
    // A Lees-Edwards cell of edges lx, ly, lz in simple shear (flow along x, gradient along y).
    void setLeesEdwardsCell(double lx, double ly, double lz);
    bool usesLeesEdwardsCell() const { return cell[0] > 0; }
    std::vector<double> getLeesEdwardsCell() const { return {cell[0], cell[1], cell[2]}; }
    // Force groups of the plugin's interaction forces (-1: none). wakeSign: +1 the physical wake,
    // -1 the thesis's sign.
    void setLubricationGroup(int group);
    int getLubricationGroup() const { return lubricationGroup; }
    void setWakeGroup(int group, double wakeSign);
    int getWakeGroup() const { return wakeGroup; }
    double getWakeSign() const { return wakeSign; }
    void setFuseBondedForces(bool value) { fuse = value; }
    bool getFuseBondedForces() const { return fuse; }
    // Worker threads on the CPU platform (0: the platform's Threads property); runs below
    // getThreadingThreshold() subunits stay on one thread.
    void setThreads(int value);
    int getThreads() const { return threads; }
    void setThreadingThreshold(int value) { threadingThreshold = value; }
    int getThreadingThreshold() const { return threadingThreshold; }
    // State (also in checkpoints): the flow rate, strain and signed shear.
    double getRate() const { return rate; }
    void setRate(double value);   // the strain step stays: the step size becomes strainStep / |rate|
    double getStrainStep() const { return strainStep; }
    double getStrain() const { return strain; }
    void setStrain(double value) { strain = value; }
    double getShear() const { return shear; }
    void setShear(double value) { shear = value; }
    // After a Context exists: how many bond/bending forces the step computes itself, and the threads it uses.
    int getNumFusedForces() const;
    int getNumThreadsUsed() const;
    // Where the step solves lubrication itself (OpenCL, CUDA): k = 0 solves, 1 iterations in all,
    // 2 most iterations of one solve, 3 solves stopped at the force's maxIterations, 4 largest
    // relative residual at the end of a solve; 0 where the force solves (Reference, CPU: ask it).
    double getSolverStatistic(int k) const;
    // The box a Lees-Edwards cell has after signed shear s (row vectors a, b, c in reduced form).
    void cellBox(double s, OpenMM::Vec3& a, OpenMM::Vec3& b, OpenMM::Vec3& c) const;
    void step(int steps) override;
    // For the kernels, at the end of a step of size dt: strain and shear advance with the flow and
    // a Lees-Edwards box follows the shear.
    void completeStep(OpenMM::ContextImpl& context, double dt);
    // The bending expressions this integrator recognises (openmm_fibre/engines/openmm/forces.py).
    static std::string StraightJointExpression();
    static std::string BentJointExpression();
    // The wake's point-force strengths of the last step (one per subunit; empty without a wake),
    // written by the kernel's step and kept in checkpoints.
    std::vector<OpenMM::Vec3> wakeStrengths;
protected:
    void initialize(OpenMM::ContextImpl& context) override;
    void cleanup() override;
    std::vector<std::string> getKernelNames() override;
    double computeKineticEnergy() override;
    void createCheckpoint(std::ostream& stream) const override;
    void loadCheckpoint(std::istream& stream) override;
    void serializeParameters(OpenMM::SerializationNode& node) const override;
    void deserializeParameters(const OpenMM::SerializationNode& node) override;
private:
    double strainStep, rate, viscosity, strain, shear, wakeSign, fieldX0, fieldX1;
    double fieldBounds[4];
    int scheme, lubricationGroup, wakeGroup, threads, threadingThreshold, fieldNx, fieldNy;
    bool fuse;
    double cell[3];
    std::vector<double> radii, gradient, fieldUx, fieldUy;
    OpenMM::Kernel kernel;
};

} // namespace FibrePlugin

#endif
