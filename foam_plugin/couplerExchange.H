/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin

Class
    Foam::functionObjects::couplerExchange

Description
    Per-time-step exchange with the Python orchestrator
    (coupler.foam.exchange).

    At start: connect, send HELLO (cell centres [m], cell volumes [m3] and the
    global cell index of each local cell -- cellProcAddressing in parallel,
    one connection per rank), then block for the solid of the first step.
    Every time step: send STATE (time, deltaT, the listed fields: by default
    p, U, rho and forceDensity) and block until the orchestrator answers
    SOLID (alpha.solid [-] and Us [m/s] of the cells with alpha.solid > 0,
    sparse: count, local cell indices, values) or STOP (OpenFOAM writes
    and ends).  After the last step END is sent.

    forceDensity [N/m3] is the integrand of the fluid force on a grain, thesis
    Eq. (A.3.43): f = -grad p + div(2 mu_eff S), Gauss-linear, with the total
    pressure p (times rhoFluid when p is kinematic, as in pimpleFoam) and
    mu_eff = rho nuEff of the turbulence model (rhoFluid nuFluid without one).
    It is computed and sent only for the cells with alpha.solid > 0 (count,
    local cell indices, values): measured, a whole-mesh fvc evaluation cost
    about 3 times the rest of the exchange at 100k cells.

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
                fields      (p U rho forceDensity);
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

    tmp<volScalarField> fluidDensity() const;
    scalar nuFluid_;
    //- Force density in the solid cells (alpha.solid > 0) [N/m3]
    void solidForceDensity(List<int64_t>& solidCells, List<vector>& force) const;
    label fieldWidth(const word& name) const;
    void receiveSolid();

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
    virtual bool write();
    virtual bool end();
};

} // End namespace functionObjects
} // End namespace Foam

#endif
