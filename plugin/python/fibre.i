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

}
