#include "FibreStokesIntegrator.h"
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/AssertionUtilities.h"
#include "openmm/serialization/SerializationNode.h"
#include <cmath>
#include <istream>
#include <ostream>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {
void refuse(const std::string& what) {
    throw OpenMMException("FibreStokesIntegrator: " + what);
}
}

FibreStokesIntegrator::FibreStokesIntegrator(double strainStep, double rate, int scheme, double viscosity)
    : strainStep(strainStep), rate(rate), viscosity(viscosity), strain(0), shear(0), wakeSign(1), fieldX0(0), fieldX1(0),
      scheme(scheme), lubricationGroup(-1), wakeGroup(-1), threads(0), threadingThreshold(20000), fieldNx(0), fieldNy(0),
      fuse(true) {
    if (!(strainStep > 0) || !std::isfinite(strainStep))
        refuse("the strain step must be finite and > 0");
    if (!(rate != 0) || !std::isfinite(rate))
        refuse("the flow rate must be finite and non-zero");
    if (scheme < Euler || scheme > Exponential)
        refuse("scheme must be 0 (Euler), 1 (Heun) or 2 (exponential)");
    if (!(viscosity > 0) || !std::isfinite(viscosity))
        refuse("viscosity must be > 0");
    setStepSize(strainStep / std::abs(rate));
    gradient.assign(9, 0.0);
    for (int k = 0; k < 4; k++)
        fieldBounds[k] = 0;
    for (int k = 0; k < 3; k++)
        cell[k] = 0;
}

int FibreStokesIntegrator::addParticle(double radius) {
    if (!(radius > 0) || !std::isfinite(radius))
        refuse("subunit radius must be > 0");
    radii.push_back(radius);
    return (int) radii.size() - 1;
}

double FibreStokesIntegrator::getParticleRadius(int index) const {
    ASSERT_VALID_INDEX(index, radii);
    return radii[index];
}

void FibreStokesIntegrator::setFlowGradient(const std::vector<double>& k) {
    if (k.size() != 9)
        refuse("the flow gradient needs nine components");
    gradient = k;
}

void FibreStokesIntegrator::setFlowGradientComponent(int k, double value) {
    if (k < 0 || k > 8)
        refuse("a flow gradient component is 0..8 (row-major)");
    gradient[k] = value;
}

void FibreStokesIntegrator::setFieldValue(int k, double ux, double uy) {
    if (k < 0 || k >= (int) fieldUx.size())
        refuse("field node index out of range (call setField first)");
    fieldUx[k] = ux;
    fieldUy[k] = uy;
}

void FibreStokesIntegrator::setField(int nx, int ny, double xmin, double xmax, double ymin, double ymax, double x0, double x1) {
    if (nx < 4 || ny < 4)
        refuse("a field needs at least 4 x 4 nodes");
    if (!(xmax > xmin) || !(ymax > ymin))
        refuse("a field's grid needs xmax > xmin and ymax > ymin");
    fieldNx = nx;
    fieldNy = ny;
    fieldBounds[0] = xmin;
    fieldBounds[1] = xmax;
    fieldBounds[2] = ymin;
    fieldBounds[3] = ymax;
    fieldUx.assign(nx * ny, 0.0);
    fieldUy.assign(nx * ny, 0.0);
    fieldX0 = x0;
    fieldX1 = x1;
}

void FibreStokesIntegrator::getField(int& nx, int& ny, double& xmin, double& xmax, double& ymin, double& ymax,
                                     std::vector<double>& ux, std::vector<double>& uy, double& x0, double& x1) const {
    nx = fieldNx;
    ny = fieldNy;
    xmin = fieldBounds[0];
    xmax = fieldBounds[1];
    ymin = fieldBounds[2];
    ymax = fieldBounds[3];
    ux = fieldUx;
    uy = fieldUy;
    x0 = fieldX0;
    x1 = fieldX1;
}

void FibreStokesIntegrator::setLeesEdwardsCell(double lx, double ly, double lz) {
    if (!(lx > 0 && ly > 0 && lz > 0))
        refuse("a Lees-Edwards cell needs three positive edges");
    cell[0] = lx;
    cell[1] = ly;
    cell[2] = lz;
}

void FibreStokesIntegrator::setLubricationGroup(int group) {
    if (group < -1 || group > 31)
        refuse("a force group is -1 (none) or 0..31");
    lubricationGroup = group;
}

void FibreStokesIntegrator::setWakeGroup(int group, double sign) {
    if (group < -1 || group > 31)
        refuse("a force group is -1 (none) or 0..31");
    if (sign != 1 && sign != -1)
        refuse("the wake sign is +1 (physical) or -1 (the thesis's)");
    wakeGroup = group;
    wakeSign = sign;
}

void FibreStokesIntegrator::setThreads(int value) {
    if (value < 0)
        refuse("threads must be >= 0 (0: the platform's)");
    threads = value;
}

void FibreStokesIntegrator::setRate(double value) {
    if (!(value != 0) || !std::isfinite(value))
        refuse("the flow rate must be finite and non-zero");
    rate = value;
    setStepSize(strainStep / std::abs(rate));
}

void FibreStokesIntegrator::cellBox(double s, Vec3& a, Vec3& b, Vec3& c) const {
    double lx = cell[0], ly = cell[1], lz = cell[2];
    // the reduced x offset of the upper image layer, as openmm_fibre.flows.cell.PeriodicCell.tilt
    double t = s * ly + 0.5 * lx;
    t = t - lx * std::floor(t / lx) - 0.5 * lx;
    if (t == 0)
        t = 1e-9 * lx;   // the Context was made triclinic (GPU platforms refuse a change later)
    a = Vec3(lx, 0, 0);
    b = Vec3(t, ly, 0);
    c = Vec3(0, 0, lz);
}

std::string FibreStokesIntegrator::StraightJointExpression() {
    return "kb*(1 + c);c = (d12^2 + d32^2 - d13^2)/(2*d12*d32);d12 = distance(p1, p2); d32 = distance(p3, p2); d13 = distance(p1, p3)";
}

std::string FibreStokesIntegrator::BentJointExpression() {
    return "0.5*kb*(angle(p1, p2, p3) - theta0)^2";
}

void FibreStokesIntegrator::initialize(ContextImpl& contextRef) {
    if (owner != nullptr && &contextRef.getOwner() != owner)
        refuse("this integrator is already bound to a Context");
    const System& system = contextRef.getSystem();
    if ((int) radii.size() != system.getNumParticles())
        refuse("needs one radius per System particle (" + std::to_string(system.getNumParticles()) + "), got " +
               std::to_string(radii.size()));
    if (usesLeesEdwardsCell() && (gradient[1] == 0 || usesField()))
        refuse("a Lees-Edwards cell needs simple shear (flow along x, gradient along y)");
    context = &contextRef;
    owner = &contextRef.getOwner();
    kernel = context->getPlatform().createKernel(IntegrateFibreStokesStepKernel::Name(), contextRef);
    kernel.getAs<IntegrateFibreStokesStepKernel>().initialize(system, *this, contextRef);
    if (wakeGroup >= 0 && wakeStrengths.size() != radii.size())
        wakeStrengths.assign(radii.size(), Vec3());
}

void FibreStokesIntegrator::cleanup() {
    kernel = Kernel();
}

std::vector<std::string> FibreStokesIntegrator::getKernelNames() {
    return {IntegrateFibreStokesStepKernel::Name()};
}

double FibreStokesIntegrator::computeKineticEnergy() {
    return kernel.getAs<IntegrateFibreStokesStepKernel>().computeKineticEnergy(*context, *this);
}

int FibreStokesIntegrator::getNumFusedForces() const {
    if (context == nullptr)
        refuse("no Context uses this integrator yet");
    return kernel.getAs<const IntegrateFibreStokesStepKernel>().getNumFusedForces();
}

double FibreStokesIntegrator::getSolverStatistic(int k) const {
    if (context == nullptr)
        refuse("no Context uses this integrator yet");
    return kernel.getAs<const IntegrateFibreStokesStepKernel>().getSolverStatistic(k);
}

int FibreStokesIntegrator::getNumThreadsUsed() const {
    if (context == nullptr)
        refuse("no Context uses this integrator yet");
    return kernel.getAs<const IntegrateFibreStokesStepKernel>().getNumThreadsUsed();
}

void FibreStokesIntegrator::step(int steps) {
    if (context == nullptr)
        refuse("no Context uses this integrator yet");
    for (int i = 0; i < steps; i++) {
        context->updateContextState();
        kernel.getAs<IntegrateFibreStokesStepKernel>().execute(*context, *this);
    }
}

void FibreStokesIntegrator::completeStep(ContextImpl& contextRef, double dt) {
    strain += dt * std::abs(rate);
    shear += dt * rate;
    if (usesLeesEdwardsCell()) {
        Vec3 a, b, c;
        cellBox(shear, a, b, c);
        contextRef.setPeriodicBoxVectors(a, b, c);
    }
}

// Checkpoints: the state that is not in the Context (rate, strain, shear, the wake's sources).
void FibreStokesIntegrator::createCheckpoint(std::ostream& stream) const {
    if (context != nullptr)
        const_cast<Kernel&>(kernel).getAs<IntegrateFibreStokesStepKernel>().syncWakeStrengths(
            *context, const_cast<FibreStokesIntegrator&>(*this), true);
    int version = 1;
    stream.write((char*) &version, sizeof(int));
    stream.write((char*) &rate, sizeof(double));
    stream.write((char*) &strain, sizeof(double));
    stream.write((char*) &shear, sizeof(double));
    int n = (int) wakeStrengths.size();
    stream.write((char*) &n, sizeof(int));
    if (n > 0)
        stream.write((char*) wakeStrengths.data(), sizeof(Vec3) * n);
}

void FibreStokesIntegrator::loadCheckpoint(std::istream& stream) {
    int version, n;
    stream.read((char*) &version, sizeof(int));
    if (version != 1)
        refuse("this checkpoint was written by another version of the integrator");
    double r;
    stream.read((char*) &r, sizeof(double));
    setRate(r);
    stream.read((char*) &strain, sizeof(double));
    stream.read((char*) &shear, sizeof(double));
    stream.read((char*) &n, sizeof(int));
    wakeStrengths.resize(n);
    if (n > 0)
        stream.read((char*) wakeStrengths.data(), sizeof(Vec3) * n);
    if (context != nullptr)
        kernel.getAs<IntegrateFibreStokesStepKernel>().syncWakeStrengths(*context, *this, false);
}

void FibreStokesIntegrator::serializeParameters(SerializationNode& node) const {
    node.setDoubleProperty("rate", rate).setDoubleProperty("strain", strain).setDoubleProperty("shear", shear);
}

void FibreStokesIntegrator::deserializeParameters(const SerializationNode& node) {
    setRate(node.getDoubleProperty("rate"));
    strain = node.getDoubleProperty("strain");
    shear = node.getDoubleProperty("shear");
}
