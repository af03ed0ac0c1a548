#include "FibreChainIntegrator.h"
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include <algorithm>
#include <cmath>
#include <istream>
#include <ostream>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {
void refuse(const std::string& what) {
    throw OpenMMException("FibreChainIntegrator: " + what);
}

bool finite(const std::vector<double>& values) {
    for (double v : values)
        if (!std::isfinite(v))
            return false;
    return true;
}

const std::vector<Vec3>* beadVectors(const FibreChainIntegrator& integrator, int kind) {
    switch (kind) {
    case 0: return &integrator.forceTotal;
    case 1: return &integrator.forceInteraction;
    case 2: return &integrator.forceBare;
    case 3: return &integrator.wakeVelocity;
    }
    refuse("bead vector kind is 0 (total force), 1 (interaction), 2 (bare) or 3 (wake velocity)");
    return nullptr;
}
}

FibreChainIntegrator::FibreChainIntegrator(double strainStep, double rate, double viscosity, double radius, int beadsPerFibre)
    : haveContacts(false), strainStep(strainStep), rate(rate), viscosity(viscosity), radius(radius), strain(0), shear(0),
      lubricationCutoff(0), contactGap(0), coefficient(0), wakeSign(0), beads(beadsPerFibre), rotation(Midpoint),
      wakeLayers(0), jointMode(Consistent), hardCoreSolve(Contacts), deviationTotal(false), tensorDeviation(false), translate(true), shifted(false), implicit(true),
      contactRule(true), hardCore(true), wakeLubrication(false), deforming(false), windowFollowsCell(false) {
    if (!(strainStep > 0) || !std::isfinite(strainStep))
        refuse("the strain step must be finite and > 0");
    if (!(rate != 0) || !std::isfinite(rate))
        refuse("the flow rate must be finite and non-zero");
    if (!(viscosity > 0) || !std::isfinite(viscosity))
        refuse("viscosity must be > 0");
    if (!(radius > 0) || !std::isfinite(radius))
        refuse("the bead radius must be > 0");
    if (beadsPerFibre < 2)
        refuse("a fibre needs at least 2 beads");
    setStepSize(strainStep / std::abs(rate));
    gradient.assign(9, 0.0);
    for (int k = 0; k < 3; k++)
        window[k] = cell[k] = 0;
    for (double& s : statistics)
        s = 0;
}

int FibreChainIntegrator::addFibre(double aspectRatio, const std::vector<double>& bodyOffsets,
                                   const std::vector<double>& centre, const std::vector<double>& bodyFrame) {
    if (owner != nullptr)
        refuse("fibres are added before the Context is made");
    if (!(aspectRatio >= 1) || !std::isfinite(aspectRatio))
        refuse("the aspect ratio must be >= 1");
    if ((int) bodyOffsets.size() != 3 * beads || centre.size() != 3 || bodyFrame.size() != 9)
        refuse("a fibre needs 3 NE offsets, a centre of 3 and a frame of 9 numbers");
    if (!finite(bodyOffsets) || !finite(centre) || !finite(bodyFrame))
        refuse("a fibre's offsets, centre and frame must be finite");
    aspect.push_back(aspectRatio);
    offsets.insert(offsets.end(), bodyOffsets.begin(), bodyOffsets.end());
    com.insert(com.end(), centre.begin(), centre.end());
    frame.insert(frame.end(), bodyFrame.begin(), bodyFrame.end());
    elastic.push_back(0);
    bendingStiffness.push_back(0);
    torsionStiffness.push_back(0);
    spacing.push_back(0);
    joints.insert(joints.end(), 3 * std::max(beads - 2, 0), 0.0);
    return (int) aspect.size() - 1;
}

void FibreChainIntegrator::setElasticFibre(int n, double kb, double kt, double b, const std::vector<double>& rotations) {
    if (owner != nullptr)
        refuse("fibres are made elastic before the Context is made");
    if (n < 0 || n >= getNumFibres())
        refuse("fibre index out of range");
    if (beads < 3)
        refuse("an elastic fibre needs NE >= 3 (a joint)");
    if (!(kb >= 0) || !(kt >= 0) || !std::isfinite(kb) || !std::isfinite(kt))
        refuse("joint stiffness must be finite and >= 0");
    if (!(b > 0) || !std::isfinite(b))
        refuse("the connector length must be > 0");
    if ((int) rotations.size() != 3 * (beads - 2) || !finite(rotations))
        refuse("an elastic fibre needs 3 (NE - 2) finite joint rotations");
    elastic[n] = 1;
    bendingStiffness[n] = kb;
    torsionStiffness[n] = kt;
    spacing[n] = b;
    std::copy(rotations.begin(), rotations.end(), joints.begin() + 3 * (beads - 2) * n);
}

bool FibreChainIntegrator::isElastic(int n) const {
    if (n < 0 || n >= getNumFibres())
        refuse("fibre index out of range");
    return elastic[n] != 0;
}

void FibreChainIntegrator::setJointMode(int value) {
    if (value != Consistent && value != Thesis)
        refuse("the joint mode is 0 (consistent) or 1 (thesis)");
    jointMode = value;
}

std::vector<double> FibreChainIntegrator::getJointRotations(int n) const {
    if (n < 0 || n >= getNumFibres())
        refuse("fibre index out of range");
    int per = 3 * std::max(beads - 2, 0);
    return std::vector<double>(joints.begin() + per * n, joints.begin() + per * (n + 1));
}

void FibreChainIntegrator::setFlowGradient(const std::vector<double>& k) {
    if (k.size() != 9 || !finite(k))
        refuse("the flow gradient needs nine finite components");
    gradient = k;
}

void FibreChainIntegrator::setRotation(int value) {
    if (value != Midpoint && value != Euler)
        refuse("rotation is 0 (midpoint) or 1 (Euler)");
    rotation = value;
}

void FibreChainIntegrator::setHardCoreSolve(int value) {
    if (value != Contacts && value != Push)
        refuse("the hard-core solve is 0 (contacts) or 1 (push)");
    hardCoreSolve = value;
}

void FibreChainIntegrator::setLubrication(double cutoff, double gap, double c, bool shift, bool solve, bool rule, bool core) {
    if (!(cutoff > 0) || !std::isfinite(cutoff))
        refuse("the lubrication cutoff must be > 0");
    if (!(gap > 0) || !(gap < cutoff))
        refuse("the contact gap must be > 0 and below the lubrication cutoff");
    if (!(c > 0) || !std::isfinite(c))
        refuse("the lubrication coefficient must be > 0");
    if (shift && !solve)
        refuse("the shifted lubrication form needs the implicit solve");
    lubricationCutoff = cutoff;
    contactGap = gap;
    coefficient = c;
    shifted = shift;
    implicit = solve;
    contactRule = rule;
    hardCore = core;
}

void FibreChainIntegrator::setWake(double sign, int layers, double wx, double wy, double wz) {
    if (sign != 1 && sign != -1)
        refuse("the wake sign is +1 (physical) or -1 (the thesis's)");
    if (layers < 0 || layers > 10)
        refuse("wake image layers are 0..10");
    if (!(wx > 0) || !(wy > 0) || !(wz > 0))
        refuse("the wake window's half-widths must be > 0 (inf: no window)");
    wakeSign = sign;
    wakeLayers = layers;
    window[0] = wx;
    window[1] = wy;
    window[2] = wz;
}

void FibreChainIntegrator::setLeesEdwardsCell(double lx, double ly, double lz) {
    if (!(lx > 0 && ly > 0 && lz > 0) || !std::isfinite(lx * ly * lz))
        refuse("a Lees-Edwards cell needs three positive edges");
    deforming = false;
    cell[0] = lx;
    cell[1] = ly;
    cell[2] = lz;
}

void FibreChainIntegrator::setDeformingCell(double lx, double ly, double lz, bool followCell) {
    if (!(lx > 0 && ly > 0 && lz > 0) || !std::isfinite(lx * ly * lz))
        refuse("a deforming cell needs three positive edges");
    cell[0] = lx;
    cell[1] = ly;
    cell[2] = lz;
    deforming = true;
    windowFollowsCell = followCell;
}

void FibreChainIntegrator::setRate(double value) {
    if (!(value != 0) || !std::isfinite(value))
        refuse("the flow rate must be finite and non-zero");
    rate = value;
    setStepSize(strainStep / std::abs(rate));
}

std::vector<double> FibreChainIntegrator::getFibreState(int n) const {
    if (n < 0 || n >= getNumFibres())
        refuse("fibre index out of range");
    std::vector<double> out(com.begin() + 3 * n, com.begin() + 3 * n + 3);
    out.insert(out.end(), frame.begin() + 9 * n, frame.begin() + 9 * n + 9);
    return out;
}

std::vector<double> FibreChainIntegrator::getBeadVectors(int kind) const {
    const std::vector<Vec3>& v = *beadVectors(*this, kind);
    std::vector<double> out(3 * v.size());
    for (size_t i = 0; i < v.size(); i++)
        for (int k = 0; k < 3; k++)
            out[3 * i + k] = v[i][k];
    return out;
}

double FibreChainIntegrator::getStatistic(int k) const {
    if (k < 0 || k > 3)
        refuse("statistic is 0 (contact events), 1 (contact-rule removals), 2 (hard-core moves) or 3 (floor hits)");
    return statistics[k];
}

void FibreChainIntegrator::initialize(ContextImpl& contextRef) {
    if (owner != nullptr && &contextRef.getOwner() != owner)
        refuse("this integrator is already bound to a Context");
    const System& system = contextRef.getSystem();
    if (getNumFibres() == 0)
        refuse("no fibres were added");
    if (getNumFibres() * beads != system.getNumParticles())
        refuse("needs NF NE = " + std::to_string(getNumFibres() * beads) + " System particles (the beads), got " +
               std::to_string(system.getNumParticles()));
    if (usesLeesEdwardsCell()) {
        for (int k = 0; k < 9; k++)
            if (k != 1 && gradient[k] != 0)
                refuse("a Lees-Edwards cell needs simple shear (flow along x, gradient along y)");
        if (gradient[1] == 0)
            refuse("a Lees-Edwards cell needs simple shear (flow along x, gradient along y)");
    }
    if (usesDeformingCell())
        for (int k = 0; k < 9; k++)
            if (k % 4 != 0 && gradient[k] != 0)
                refuse("a deforming cell needs a diagonal (extensional) gradient");
    if (jointMode == Thesis)
        for (int f = 0; f < getNumFibres(); f++)
            if (elastic[f] && !(bendingStiffness[f] > 0 && torsionStiffness[f] > 0))
                refuse("the thesis joint mode needs k_b > 0 and k_t > 0 (eq. 3.13 with k = 0 gives infinite angles)");
    size_t n = system.getNumParticles();
    for (std::vector<Vec3>* v : {&forceTotal, &forceInteraction, &forceBare, &wakeVelocity})
        if (v->size() != n)
            v->assign(n, Vec3());
    context = &contextRef;
    owner = &contextRef.getOwner();
    kernel = context->getPlatform().createKernel(IntegrateFibreChainStepKernel::Name(), contextRef);
    kernel.getAs<IntegrateFibreChainStepKernel>().initialize(system, *this, contextRef);
}

void FibreChainIntegrator::cleanup() {
    kernel = Kernel();
}

std::vector<std::string> FibreChainIntegrator::getKernelNames() {
    return {IntegrateFibreChainStepKernel::Name()};
}

void FibreChainIntegrator::step(int steps) {
    if (context == nullptr)
        refuse("no Context uses this integrator yet");
    for (int i = 0; i < steps; i++) {
        context->updateContextState();
        kernel.getAs<IntegrateFibreChainStepKernel>().execute(*context, *this);
    }
}

// Checkpoints: everything not in the Context (its positions and velocities are the beads'). As
// the NumPy engine's, a restored run has no contacts recorded for its first step's lagged rule.
void FibreChainIntegrator::createCheckpoint(std::ostream& stream) const {
    int version = 2, nf = getNumFibres(), n = (int) forceTotal.size();
    stream.write((char*) &version, sizeof(int));
    stream.write((char*) &nf, sizeof(int));
    stream.write((char*) &n, sizeof(int));
    for (double value : {rate, strain, shear})
        stream.write((char*) &value, sizeof(double));
    stream.write((char*) statistics, sizeof(statistics));
    stream.write((char*) com.data(), sizeof(double) * com.size());
    stream.write((char*) frame.data(), sizeof(double) * frame.size());
    for (const std::vector<Vec3>* v : {&forceTotal, &forceInteraction, &forceBare, &wakeVelocity})
        stream.write((char*) v->data(), sizeof(Vec3) * n);
    stream.write((char*) joints.data(), sizeof(double) * joints.size());
}

void FibreChainIntegrator::loadCheckpoint(std::istream& stream) {
    int version, nf, n;
    stream.read((char*) &version, sizeof(int));
    if (version != 1 && version != 2)
        refuse("this checkpoint was written by another version of the integrator");
    stream.read((char*) &nf, sizeof(int));
    stream.read((char*) &n, sizeof(int));
    if (nf != getNumFibres() || n != getNumFibres() * beads)
        refuse("this checkpoint holds another number of fibres or beads");
    double r;
    stream.read((char*) &r, sizeof(double));
    setRate(r);
    stream.read((char*) &strain, sizeof(double));
    stream.read((char*) &shear, sizeof(double));
    stream.read((char*) statistics, sizeof(statistics));
    stream.read((char*) com.data(), sizeof(double) * com.size());
    stream.read((char*) frame.data(), sizeof(double) * frame.size());
    for (std::vector<Vec3>* v : {&forceTotal, &forceInteraction, &forceBare, &wakeVelocity}) {
        v->resize(n);
        stream.read((char*) v->data(), sizeof(Vec3) * n);
    }
    // Version 1 (rigid fibres only) holds no joint rotations.
    if (version >= 2)
        stream.read((char*) joints.data(), sizeof(double) * joints.size());
    else
        for (int f = 0; f < nf; f++)
            if (elastic[f])
                refuse("this checkpoint was written before elastic fibres were compiled; it holds no joint rotations");
    contacts.clear();
    haveContacts = false;
}
