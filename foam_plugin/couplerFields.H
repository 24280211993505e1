/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin

Description
    The two fields the orchestrator imposes on the fluid, shared by the
    exchange function object (which fills them) and the reset fvOption
    (which applies them): the solid volume fraction "alpha.solid" [-], the
    rigid solid velocity "Us" [m/s], the solid density "rho.solid" [kg/m3]
    and the per-cell reset choice "limit.solid" [-]; and the one the reset
    fills for the exchange, "resetForce" [N] (never read from files).  Whoever needs them first creates
    them in the mesh registry, reading them from the time folder when
    present (so a case can also impose them from files) and zero otherwise.

\*---------------------------------------------------------------------------*/

#ifndef couplerFields_H
#define couplerFields_H

#include "volFields.H"

namespace Foam
{
namespace coupler
{
    extern const word alphaSolidName;
    extern const word solidVelocityName;
    extern const word solidDensityName;
    extern const word solidLimitName;
    extern const word resetForceName;

    volScalarField& alphaSolid(const fvMesh& mesh);
    volVectorField& solidVelocity(const fvMesh& mesh);

    //- Solid density per cell [kg/m3]; 0 where the run's rhoSolid applies
    volScalarField& solidDensity(const fvMesh& mesh);

    //- Per-cell reset choice [-]: > 0.5 resets U = Us (limit), else Eq. (A.3.70)
    volScalarField& solidLimit(const fvMesh& mesh);

    //- Momentum the reset took out of each cell in the current step [N]:
    //  rho_f (U_before - U_after) V / deltaT of the step's last correct(U)
    volVectorField& resetForce(const fvMesh& mesh);
}
}

#endif
