#ifndef FIBRE_CHAIN_INTEGRATOR_H_
#define FIBRE_CHAIN_INTEGRATOR_H_

// The fibre-level step of the chain-of-spheres method (Joung 2003, Part II, section 3.3) as a
// compiled OpenMM integrator: the same equations, in the same order, as the package's NumPy engine
// (openmm_fibre/chain/engine.py, ChainEngine), which stays the readable reference.
//
// The System's particles are the beads, fibre n owning particles n NE .. n NE + NE - 1 (every
// fibre has NE beads of radius a). They feel no OpenMM forces: each step moves every fibre as a
// whole body, which no per-degree-of-freedom CustomIntegrator can express,
//
//   r_c' = exp(K dt) r_c + dt U                                   (3.27, A16)
//   frame' = exp([w dt]x) frame,  w = w_J(P) + w_Delta            (3.28-3.31)
//   x' = r_c' + frame' . body offsets,  v' = (x' - x) / dt         (3.32)
//
// with U, w_Delta the deviational translation and rotation of the interaction forces: solved with
// the lubrication they meet in the same step (implicit, the default), or from the previous step's
// forces (lagged, as the thesis iterates) with the contact rule. Then the bead forces at the new
// positions: drag relative to the flow, lubrication (3.10) between beads of different fibres and
// periodic images, and the Oseen wake (3.7-3.8) of the previous step's drag of the undisturbed
// motion (plus lubrication, on request) from the other fibres and every image (single
// reflection). Fibres whose centre left a Lees-Edwards cell re-enter it whole. Time is physical;
// one step covers strainStep strain.
//
// Fibres are rigid (straight or curved, any body offsets) or elastic (straight at rest, joints of
// stiffness k_b, k_t: setElasticFibre), their beads laid each step in the shape their joints take
// (ChainJoints.h): the thesis's quasi-static lesser-moment rule with P carried forward as the bent
// chord, or the consistent implicit joint step (setJointMode). Kernels: Reference and CPU (plugin/reference/ReferenceFibreChainKernel.cpp; on CPU the wake's
// sum is threaded). Clusters of fibres coupled by lubrication are solved one at a time.

#include "openmm/Integrator.h"
#include "openmm/Kernel.h"
#include "openmm/Vec3.h"
#include <string>
#include <vector>

namespace FibrePlugin {

class FibreChainIntegrator : public OpenMM::Integrator {
public:
    enum Rotation { Midpoint = 0, Euler = 1 };
    enum JointMode { Consistent = 0, Thesis = 1 };
    enum HardCoreSolve { Contacts = 0, Push = 1 };
    // strainStep > 0, rate != 0 (the step in time is strainStep / |rate|), viscosity eta > 0,
    // bead radius a > 0 (drag zeta = 6 pi eta a), beadsPerFibre NE >= 2.
    FibreChainIntegrator(double strainStep, double rate, double viscosity, double radius, int beadsPerFibre);
    // One per fibre, in particle order: Jeffery's aspect ratio (>= 1), the NE body offsets (3 NE
    // numbers, bead nu at com + frame . offset_nu), the centre of mass (3) and the body frame
    // (9, row-major; its columns are the body axes).
    int addFibre(double aspectRatio, const std::vector<double>& offsets, const std::vector<double>& com,
                 const std::vector<double>& frame);
    // Make fibre n elastic: joint stiffness k_b, k_t (>= 0; both > 0 in the thesis mode), connector
    // length b (its straight body offsets are b apart) and its joint rotations now, 3 (NE - 2)
    // numbers in the lab frame (chain.shape.joint_rotations of its beads). Needs NE >= 3.
    void setElasticFibre(int n, double bendingStiffness, double torsionStiffness, double spacing,
                         const std::vector<double>& rotations);
    bool isElastic(int n) const;
    // Consistent: torque-free loads and an implicit joint step converged in dt, P moved by the
    // fibre's angular velocity only; Thesis: the static response by the lesser-moment rule (3.21)
    // to the previous step's total bead forces, P set to the bent chord (A14).
    void setJointMode(int value);
    int getJointMode() const { return jointMode; }
    // Fibre n's joint rotations after the last step, 3 (NE - 2) numbers (zero for a rigid fibre).
    std::vector<double> getJointRotations(int n) const;
    int getNumFibres() const { return (int) aspect.size(); }
    int getBeadsPerFibre() const { return beads; }
    double getRadius() const { return radius; }
    double getViscosity() const { return viscosity; }
    // The unit velocity gradient K_hat, row-major K[3i+j] = du_i/dx_j (K = rate K_hat).
    void setFlowGradient(const std::vector<double>& k);
    const std::vector<double>& getFlowGradient() const { return gradient; }
    // Whole-body motion: the rotation's time integration (Midpoint: Jeffery's rate at the half-step
    // orientation; Euler: at the start), whether every bead force drives the deviation (the literal
    // eq. 3.23) or the interaction forces only, eq. 3.31's closed form or the tensor solve, and
    // whether the interaction forces also translate the centre (A16).
    void setRotation(int value);
    int getRotation() const { return rotation; }
    void setDeviationFromTotal(bool value) { deviationTotal = value; }
    bool getDeviationFromTotal() const { return deviationTotal; }
    void setTensorDeviation(bool value) { tensorDeviation = value; }
    bool getTensorDeviation() const { return tensorDeviation; }
    void setTranslateDeviation(bool value) { translate = value; }
    bool getTranslateDeviation() const { return translate; }
    // Lubrication (3.10) between beads of different fibres: the largest gap h - 2a (cutoff), the
    // contact gap eps, the coefficient c of F = -c eta a^2 / gap (rhat . V_rel) rhat, the shifted
    // form c (1/gap - 1/cutoff) (implicit only), the implicit solve or the lagged force with the
    // contact rule (contactRule), and the hard core (overlapping fibres moved apart, counted).
    void setLubrication(double cutoff, double contactGap, double coefficient, bool shifted, bool implicit,
                        bool contactRule, bool hardCore);
    bool usesLubrication() const { return lubricationCutoff > 0; }
    // The hard core's rule: Contacts (every overlap at once, fibres translated and turned whole,
    // the displacements of least drag) or Push (each fibre translated along its deepest overlap).
    void setHardCoreSolve(int value);
    int getHardCoreSolve() const { return hardCoreSolve; }
    // The Oseen wake: sign +1 physical (a bead pushes the fluid with -F), -1 the thesis's printed
    // sign; image layers 0..10 each way; the half-widths of the cubic window (inf: none).
    void setWake(double sign, int layers, double windowX, double windowY, double windowZ);
    bool usesWake() const { return wakeSign != 0; }
    // The wake's sources: the drag of the undisturbed motion (default), or drag plus lubrication
    // (ChainMethod.wake_sources).
    void setWakeSourcesIncludeLubrication(bool value) { wakeLubrication = value; }
    bool getWakeSourcesIncludeLubrication() const { return wakeLubrication; }
    // A Lees-Edwards cell of edges lx, ly, lz (simple shear: flow along x, gradient along y).
    void setLeesEdwardsCell(double lx, double ly, double lz);
    bool usesLeesEdwardsCell() const { return cell[0] > 0 && !deforming; }
    // A cell of edges lx, ly, lz that deforms with a diagonal (extensional) gradient instead: edges
    // L_i exp(K_ii shear), images moving at K s (ChainEngine's deforming cell, spec A21). With
    // windowFollowsCell the wake's window half-widths are the edges of the moment.
    void setDeformingCell(double lx, double ly, double lz, bool windowFollowsCell);
    bool usesDeformingCell() const { return cell[0] > 0 && deforming; }
    bool usesCell() const { return cell[0] > 0; }
    // State (also in checkpoints).
    double getRate() const { return rate; }
    void setRate(double value);
    double getStrainStep() const { return strainStep; }
    double getStrain() const { return strain; }
    void setStrain(double value) { strain = value; }
    double getShear() const { return shear; }
    void setShear(double value) { shear = value; }
    // Fibre n's centre of mass (3) then its frame (9, row-major).
    std::vector<double> getFibreState(int n) const;
    // Bead vectors after the last step, 3 NF NE numbers: kind 0 the total force of the fluid,
    // 1 the interaction forces (lubrication + zeta V'), 2 the wake's sources,
    // 3 the wake velocity V'.
    std::vector<double> getBeadVectors(int kind) const;
    // Counters: 0 contact events, 1 contact-rule removals, 2 hard-core moves, 3 gyration floor hits.
    double getStatistic(int k) const;
    void step(int steps) override;
    // For the kernel.
    struct Contact {
        int i, j;
        OpenMM::Vec3 normal;
    };
    std::vector<double> aspect, offsets, com, frame, gradient;
    std::vector<int> elastic;                    // per fibre: 1 elastic
    std::vector<double> bendingStiffness, torsionStiffness, spacing, joints;   // joints: 3 (NE - 2) per fibre
    std::vector<OpenMM::Vec3> forceTotal, forceInteraction, forceBare, wakeVelocity;
    std::vector<Contact> contacts;     // the last step's pairs below the contact gap (lagged rule)
    bool haveContacts;
    double statistics[4];
    double strainStep, rate, viscosity, radius, strain, shear;
    double lubricationCutoff, contactGap, coefficient, wakeSign, window[3], cell[3];
    int beads, rotation, wakeLayers, jointMode, hardCoreSolve;
    bool deviationTotal, tensorDeviation, translate, shifted, implicit, contactRule, hardCore, wakeLubrication;
    bool deforming, windowFollowsCell;
protected:
    void initialize(OpenMM::ContextImpl& context) override;
    void cleanup() override;
    std::vector<std::string> getKernelNames() override;
    double computeKineticEnergy() override { return 0.0; }
    void createCheckpoint(std::ostream& stream) const override;
    void loadCheckpoint(std::istream& stream) override;
private:
    OpenMM::Kernel kernel;
};

} // namespace FibrePlugin

#endif
