/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin

Class
    Foam::fv::couplerSolidReset

Description
    Mass-weighted reset of the cell velocity towards the rigid solid velocity,
    thesis Eq. (A.3.70):

        U = (rho_s alpha Us + rho_f (1 - alpha) U) / (rho_s alpha + rho_f (1 - alpha))

    (reset blend, the default) or, with reset limit, U = Us in every cell with
    alpha > 0 (the limit of applying the blend again and again; the native
    path's reset for grains of >= 5 cells per diameter), or, with reset
    field, the limit where the per-cell field limit.solid > 0.5 and the blend
    elsewhere (the native "auto" reset is per grain: the exchange fills
    limit.solid from the orchestrator's solid_limit),
    applied in correct(U), which the stock solvers (interFoam, pimpleFoam)
    call after every pressure corrector.  alpha = alpha.solid [-] and
    Us [m/s] are the fields the exchange function object fills (or read from
    the time folder).  rho_f is the mixture density field "rho" where it
    exists (interFoam: water + air) and rhoFluid otherwise.  rho_s is the
    per-cell field rho.solid [kg/m3] where it is > 0 (grains of several
    densities; the exchange fills it when the Python end sends densities)
    and rhoSolid elsewhere.

    Momentum taken out: the field resetForce [N] holds, after every
    correct(U), rho_f (U_before - U_after) V / deltaT of that call, so at
    the end of a step it is the removal of the step's last corrector (the
    exchange sends it).  Why the last and not the sum over correctors: each
    PISO corrector rebuilds U from U^n, the neighbours and the new pressure
    (HbyA does not contain the cell's own U), so the earlier removals are
    overwritten, not added; their sum is about nCorrectors times the
    momentum the solid takes from the fluid in a steady flow.  With
    resetMomentum sum the calls are added instead (for comparison).

    The solvers set the face flux phi before correct(U); with correctPhi on,
    the same mass weight (interpolated to faces) blends phi towards the
    solid's flux Us_f . S_f, so that the transport of momentum and of
    alpha.water in the next step sees the reset velocity.

Usage
    In constant/fvOptions:
        solidReset
        {
            type            couplerSolidReset;
            rhoSolid        2650;      // kg/m3
            rhoFluid        998.2;     // kg/m3, used without a "rho" field
            reset           blend;     // blend: Eq. (A.3.70); limit: U = Us where alpha > 0;
                                       // field: limit where limit.solid > 0.5, else blend
            resetMomentum   last;      // last | sum (resetForce over the step's correctors)
            correctPhi      false;
            storeBeforeReset false;    // also write U.beforeReset (tests)
        }

\*---------------------------------------------------------------------------*/

#ifndef couplerSolidReset_H
#define couplerSolidReset_H

#include "fvOption.H"
#include "volFields.H"

namespace Foam
{
namespace fv
{

class couplerSolidReset
:
    public option
{
    scalar rhoSolid_;
    scalar rhoFluid_;
    Switch correctPhi_;
    Switch storeBeforeReset_;
    //- Reset every covered cell fully to Us (the dt -> 0 limit of the blend)
    bool limit_;
    //- Per-cell choice from the field limit.solid
    bool limitField_;
    //- Add the removals of a step's correctors instead of keeping the last
    bool sumMomentum_;
    //- Time index of the last correct(U) (a new step zeroes resetForce)
    label lastTimeIndex_;

public:

    TypeName("couplerSolidReset");

    couplerSolidReset
    (
        const word& name,
        const word& modelType,
        const dictionary& dict,
        const fvMesh& mesh
    );

    virtual ~couplerSolidReset() = default;

    virtual void correct(volVectorField& U);

    virtual bool read(const dictionary& dict);
};

} // End namespace fv
} // End namespace Foam

#endif
