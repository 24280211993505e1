/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin

Class
    Foam::functionObjects::couplerExchange

Description
    Per-time-step exchange with the Python orchestrator
    (coupler.foam.exchange).

    At start: connect, send HELLO (the run's token, cell centres [m], cell
    volumes [m3] and the global cell index of each local cell --
    cellProcAddressing in parallel, one connection per rank), then block for
    the solid of the first step.  Every time step: send STATE (time, deltaT,
    the listed fields: by default p, U, rho and forceDensity) and block
    until the orchestrator answers SOLID (alpha.solid [-] and Us [m/s] of
    the cells with alpha.solid > 0, sparse: count, local cell indices,
    values; then rho.solid [kg/m3] and limit.solid [-] of the same cells
    when its meta says "density 1" / "limit 1") or STOP (OpenFOAM writes
    and ends).  After the last step END is sent.

    The SOLID meta may carry "deltaT <s>": the next step's size, applied
    with Time::setDeltaT before the step (as the preCICE OpenFOAM adapter
    does; the case runs with adjustTimeStep no, so the solver keeps it).
    While it waits for SOLID the plugin also answers WRITE (write the time
    folder now, reply WRITTEN with the time name: a checkpoint) and FIELDS
    (reply FIELDS_DATA with the outputFields of every local cell: the cell
    fields an orchestrator reads at its output times only).

    The SOLID meta may instead carry "until <t>" (a fluid-only run: one
    exchange per output interval): OpenFOAM then takes its own steps --
    adjustTimeStep with maxCo, or the fixed step "deltaT <s>" when the meta
    has one -- without exchanging, each step shortened where it would pass
    t (adjustTimeStep() and execute()), and sends STATE once it reaches t.

    resetForce [N] (sparse, the cells with alpha.solid > 0) is the momentum
    the couplerSolidReset fvOption took out in the step just taken.

    forceDensity [N/m3] is the integrand of the fluid force on a grain, thesis
    Eq. (A.3.43): f = -grad p + div(2 mu_eff S), Gauss-linear, with the total
    pressure p (times rhoFluid when p is kinematic, as in pimpleFoam) and
    mu_eff = rho nuEff of the turbulence model (rhoFluid nuFluid without one).
    It is computed and sent only for the cells with alpha.solid > 0 (count,
    local cell indices, values): measured, a whole-mesh fvc evaluation cost
    about 3 times the rest of the exchange at 100k cells.  With a kinematic
    p (pimpleFoam: no gravity in the solver) and a "gravity" vector given,
    -rhoFluid g is added: the hydrostatic pressure gradient the solver
    leaves out, so that sum alpha f V holds the buoyancy as on interFoam.

Usage
    In system/controlDict:
        libs ("/abs/path/libcouplerFoam.so");
        functions
        {
            coupler
            {
                type        couplerExchange;
                transport   unix;          // unix | tcp | file
                address     "/tmp/run/coupler.sock";  // socket or folder
                port        0;             // tcp only
                timeout     30;            // s, dead/silent peer limit
                peerPid     1234;          // optional: checked in file mode
                fields      (p U rho forceDensity resetForce);
                outputFields (p alpha.water nut);  // FIELDS reply
                token       "a1b2...";     // echoed in HELLO
                gravity     (0 0 -9.81);   // m/s2, kinematic-p solvers only
                sharedMemory "/dev/shm/x"; // optional: state arrays via <prefix>.<rank>
                rhoFluid    998.2;         // kg/m3 without a "rho" field
                nuFluid     1.004e-6;      // m2/s without a turbulence model
            }
        }

\*---------------------------------------------------------------------------*/

#ifndef couplerExchange_H
#define couplerExchange_H

#include "fvMeshFunctionObject.H"
#include "volFields.H"
#include "couplerChannel.H"

#include <chrono>
#include <memory>

namespace Foam
{
namespace functionObjects
{

class couplerExchange
:
    public fvMeshFunctionObject
{
    std::unique_ptr<couplerChannel> channel_;
    wordList fields_;
    word pName_;
    scalar rhoFluid_;
    bool stopped_;
    bool ended_;
    //- Shared-memory payload (sharedMemory <prefix>; unix and tcp only)
    std::string shmPath_;
    char* shm_;
    size_t shmBytes_;
    double exchangeSeconds_;
    //- Part of exchangeSeconds_ spent waiting for the reply (incl. the peer's work)
    double waitSeconds_;
    //- Part of exchangeSeconds_ spent sending the state
    double sendSeconds_;
    std::chrono::steady_clock::time_point lastReturn_;
    word token_;
    wordList outputFields_;
    vector gravity_;
    //- Fluid-only stepping: exchange only once time reaches until_
    bool hasUntil_;
    scalar until_;
    //- Fixed step of the until-stepping (<= 0: OpenFOAM's adaptive step)
    scalar untilDeltaT_;
    //- The step dt from time t, shortened to land on until_
    scalar landing(scalar t, scalar dt) const;

    tmp<volScalarField> fluidDensity() const;
    scalar nuFluid_;
    //- Force density in the solid cells (alpha.solid > 0) [N/m3]
    void solidForceDensity(List<int64_t>& solidCells, List<vector>& force) const;
    label fieldWidth(const word& name) const;
    void receiveSolid();
    void applySolid(const couplerChannel::message& msg);
    void sendOutputFields();

public:

    TypeName("couplerExchange");

    couplerExchange
    (
        const word& name,
        const Time& runTime,
        const dictionary& dict
    );

    virtual ~couplerExchange() = default;

    virtual bool read(const dictionary& dict);
    virtual bool execute();
    virtual bool adjustTimeStep();
    virtual bool write();
    virtual bool end();
};

} // End namespace functionObjects
} // End namespace Foam

#endif
