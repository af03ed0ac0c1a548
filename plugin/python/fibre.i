// SWIG interface: FibreLubricationForce as an ordinary openmm.Force subclass in Python.
%module(package="openmm_fibre_plugin") fibre

%import(module="openmm") "swig/OpenMMSwigHeaders.i"
%fragment("SWIG_AsVal_double");
%include "swig/typemaps.i"

%{
#include "OpenMM.h"
#include "OpenMMAmoeba.h"
#include "OpenMMDrude.h"
#include "openmm/RPMDIntegrator.h"
#include "openmm/RPMDMonteCarloBarostat.h"
#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "FibreStokesIntegrator.h"
#include "FibreChainIntegrator.h"
%}

// C++ exceptions (OpenMMException) as Python exceptions, not an abort.
%exception {
    try {
        $action
    } catch (std::exception& e) {
        PyErr_SetString(PyExc_Exception, e.what());
        SWIG_fail;
    }
}

// Sequences of numbers in and out of the chain integrator, without NumPy's C API (OpenMM's own
// std::vector<double> typemaps need it).
%typemap(in) const std::vector<double>& (std::vector<double> temp) {
    PyObject* seq = PySequence_Fast($input, "expected a sequence of numbers");
    if (seq == NULL)
        SWIG_fail;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    temp.resize(n);
    for (Py_ssize_t i = 0; i < n; i++)
        temp[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
    Py_DECREF(seq);
    if (PyErr_Occurred())
        SWIG_fail;
    $1 = &temp;
}
%typemap(typecheck, precedence=SWIG_TYPECHECK_DOUBLE_ARRAY) const std::vector<double>& {
    $1 = PySequence_Check($input) ? 1 : 0;
}
%typemap(out) std::vector<double> {
    $result = PyList_New($1.size());
    for (size_t i = 0; i < $1.size(); i++)
        PyList_SET_ITEM($result, i, PyFloat_FromDouble($1[i]));
}

%apply int& OUTPUT { int& body };
%apply double& OUTPUT { double& radius };

namespace FibrePlugin {

class FibreLubricationForce : public OpenMM::Force {
public:
    FibreLubricationForce(double viscosity, double cutoffGap, double contactGap);
    int addParticle(int body, double radius);
    int getNumParticles() const;
    void getParticleParameters(int index, int& body, double& radius) const;
    void setParticleParameters(int index, int body, double radius);
    double getViscosity() const;
    double getCutoffGap() const;
    double getContactGap() const;
    double getMaxInteractionDistance() const;
    void setShifted(bool value);
    bool getShifted() const;
    bool usesFlowGradient() const;
    static double MovingImageMargin();
    void setSolve(bool value);
    bool getSolve() const;
    void setSolverTolerance(double value);
    double getSolverTolerance() const;
    void setSolverMaxIterations(int value);
    int getSolverMaxIterations() const;
    double getSolverStatistic(OpenMM::Context& context, int k);
    void setUsesPeriodicBoundaryConditions(bool periodic);
    bool usesPeriodicBoundaryConditions() const;

    %extend {
        // The unit velocity gradient, row-major K[3i+j] = dv_i/dx_j (nine numbers; no NumPy typemaps needed).
        void setFlowGradient(double k00, double k01, double k02, double k10, double k11, double k12,
                             double k20, double k21, double k22) {
            self->setFlowGradient({k00, k01, k02, k10, k11, k12, k20, k21, k22});
        }
        double getFlowGradientComponent(int k) const {
            return self->getFlowGradient().at(k);
        }
        static FibrePlugin::FibreLubricationForce& cast(OpenMM::Force& force) {
            return dynamic_cast<FibrePlugin::FibreLubricationForce&>(force);
        }
        static bool isinstance(OpenMM::Force& force) {
            return (dynamic_cast<FibrePlugin::FibreLubricationForce*>(&force) != NULL);
        }
    }
};


class FibreWakeForce : public OpenMM::Force {
public:
    FibreWakeForce(double viscosity);
    int addParticle(int body, double radius);
    int getNumParticles() const;
    void getParticleParameters(int index, int& body, double& radius) const;
    double getViscosity() const;
    void setLayers(int value);
    int getLayers() const;
    void setExcludeSameBody(bool value);
    bool getExcludeSameBody() const;
    void setWindow(double radius);
    double getWindow() const;
    void setUsesPeriodicBoundaryConditions(bool periodic);
    bool usesPeriodicBoundaryConditions() const;

    %extend {
        static FibrePlugin::FibreWakeForce& cast(OpenMM::Force& force) {
            return dynamic_cast<FibrePlugin::FibreWakeForce&>(force);
        }
        static bool isinstance(OpenMM::Force& force) {
            return (dynamic_cast<FibrePlugin::FibreWakeForce*>(&force) != NULL);
        }
    }
};

class FibreStokesIntegrator : public OpenMM::Integrator {
public:
    FibreStokesIntegrator(double strainStep, double rate, int scheme, double viscosity);
    int addParticle(double radius);
    int getNumParticles() const;
    double getParticleRadius(int index) const;
    int getScheme() const;
    double getViscosity() const;
    void setFlowGradientComponent(int k, double value);
    void setField(int nx, int ny, double xmin, double xmax, double ymin, double ymax, double x0, double x1);
    void setFieldValue(int k, double ux, double uy);
    bool usesField() const;
    void setLeesEdwardsCell(double lx, double ly, double lz);
    bool usesLeesEdwardsCell() const;
    void setLubricationGroup(int group);
    int getLubricationGroup() const;
    void setWakeGroup(int group, double wakeSign);
    int getWakeGroup() const;
    double getWakeSign() const;
    void setFuseBondedForces(bool value);
    bool getFuseBondedForces() const;
    void setThreads(int value);
    int getThreads() const;
    void setThreadingThreshold(int value);
    int getThreadingThreshold() const;
    double getRate() const;
    void setRate(double value);
    double getStrainStep() const;
    double getStrain() const;
    void setStrain(double value);
    double getShear() const;
    void setShear(double value);
    int getNumFusedForces() const;
    int getNumThreadsUsed() const;
    double getSolverStatistic(int k) const;
    void step(int steps);

    %extend {
        double getFlowGradientComponent(int k) const {
            return self->getFlowGradient().at(k);
        }
        static FibrePlugin::FibreStokesIntegrator& cast(OpenMM::Integrator& integrator) {
            return dynamic_cast<FibrePlugin::FibreStokesIntegrator&>(integrator);
        }
        static bool isinstance(OpenMM::Integrator& integrator) {
            return (dynamic_cast<FibrePlugin::FibreStokesIntegrator*>(&integrator) != NULL);
        }
    }
};

class FibreChainIntegrator : public OpenMM::Integrator {
public:
    FibreChainIntegrator(double strainStep, double rate, double viscosity, double radius, int beadsPerFibre);
    int addFibre(double aspectRatio, const std::vector<double>& offsets, const std::vector<double>& com,
                 const std::vector<double>& frame);
    void setElasticFibre(int n, double bendingStiffness, double torsionStiffness, double spacing,
                         const std::vector<double>& rotations);
    bool isElastic(int n) const;
    void setJointMode(int value);
    int getJointMode() const;
    std::vector<double> getJointRotations(int n) const;
    int getNumFibres() const;
    int getBeadsPerFibre() const;
    double getRadius() const;
    double getViscosity() const;
    void setFlowGradient(const std::vector<double>& k);
    void setRotation(int value);
    int getRotation() const;
    void setDeviationFromTotal(bool value);
    bool getDeviationFromTotal() const;
    void setTensorDeviation(bool value);
    bool getTensorDeviation() const;
    void setTranslateDeviation(bool value);
    bool getTranslateDeviation() const;
    void setLubrication(double cutoff, double contactGap, double coefficient, bool shifted, bool implicit,
                        bool contactRule, bool hardCore);
    bool usesLubrication() const;
    void setHardCoreSolve(int value);
    int getHardCoreSolve() const;
    void setWake(double sign, int layers, double windowX, double windowY, double windowZ);
    bool usesWake() const;
    void setWakeSourcesIncludeLubrication(bool value);
    bool getWakeSourcesIncludeLubrication() const;
    void setLeesEdwardsCell(double lx, double ly, double lz);
    bool usesLeesEdwardsCell() const;
    void setDeformingCell(double lx, double ly, double lz, bool windowFollowsCell);
    bool usesDeformingCell() const;
    double getRate() const;
    void setRate(double value);
    double getStrainStep() const;
    double getStrain() const;
    void setStrain(double value);
    double getShear() const;
    void setShear(double value);
    std::vector<double> getFibreState(int n) const;
    std::vector<double> getBeadVectors(int kind) const;
    double getStatistic(int k) const;
    void step(int steps);

    %extend {
        static FibrePlugin::FibreChainIntegrator& cast(OpenMM::Integrator& integrator) {
            return dynamic_cast<FibrePlugin::FibreChainIntegrator&>(integrator);
        }
        static bool isinstance(OpenMM::Integrator& integrator) {
            return (dynamic_cast<FibrePlugin::FibreChainIntegrator*>(&integrator) != NULL);
        }
    }
};

}
