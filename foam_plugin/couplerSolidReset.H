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
    applied to the momentum matrix in constrain(UEqn) (forcing matrix, the
    default, below) and, for the limit cells, again in correct(U), which the
    stock solvers (interFoam, pimpleFoam) call after every pressure
    corrector (forcing correct: in correct(U) only).  alpha = alpha.solid [-] and
    Us [m/s] are the fields the exchange function object fills (or read from
    the time folder).  rho_f is the mixture density field "rho" where it
    exists (interFoam: water + air) and rhoFluid otherwise.  rho_s is the
    per-cell field rho.solid [kg/m3] where it is > 0 (grains of several
    densities; the exchange fills it when the Python end sends densities)
    and rhoSolid elsewhere.

    Forcing of the momentum matrix (forcing matrix, the default): the
    stock solvers call constrain(UEqn) before the momentum predictor and
    before H() and A() feed the pressure equation.  There, in every cell
    that takes the limit, UEqn.setValues(cells, Us) replaces the cell's row
    by A U = A Us (its neighbour coefficients move to the neighbours'
    sources), so that H/A = Us and HbyA carries the solid's velocity into
    the pressure equation: the pressure sees the solid, as the native
    fluid's projection of the reset prediction does (direct forcing,
    Uhlmann 2005, J. Comput. Phys. 209, 448).  In a blended cell the row
    gets the implicit relaxation k (Us - U), k = A w / (1 - w) with the
    mass weight w of Eq. (A.3.70), so that

        (A + k) U = H + k Us,   H/(A + k) + k Us/(A + k) = (1 - w) H/A + w Us,

    Eq. (A.3.70) applied to HbyA; the corrected U = HbyA - grad p/(A + k)
    is then (1 - w) u* + w Us with u* = (H - grad p)/A the unconstrained
    velocity, so correct(U) leaves blended cells as they are and resets
    only the limit cells (U = Us after the pressure gradient moved them).
    Incremental limit rows (incremental yes, the default; pimpleFoam's
    kinematic matrix with its field p): the limit row's source also gets
    V grad(p^n), the pressure gradient at the start of the step, so that
    HbyA = Us + grad(p^n)/A there and the corrected U = Us + (grad p^n -
    grad p^{n+1})/A, as the native fluid's incremental projection of a
    reset prediction that already carried -grad P^n (u^F = us, u = us -
    dt/rho grad(P^{n+1} - P^n)).  Without it the limit cell's flux carries
    -grad(p)/A of the whole pressure, a leak through the grain of order
    dt |grad p|: a held sphere's drag came out 2.2 % above the native one
    at the coupled tests' step and 1.3 % at half of it.  The predictor
    then gives U = Us in the limit cells (its -grad p cancels the added
    source), and Eq. (1)'s first term takes -V grad(p^n) so that (1) is
    unchanged: rho_f V (H* - A Us - grad p^{n+1}).  interFoam's dynamic
    matrix (p_rgh, rho in the matrix) keeps the plain limit row.
    With forcing correct the matrix is left alone and correct(U) applies
    Eq. (A.3.70) (or its limit) to the corrected U, the former scheme: the
    pressure never sees the solid and the flux passes through the grain.

    Momentum taken out: the field resetForce [N] holds the momentum per
    unit time that the solid takes out of the fluid in the step.  With
    forcing matrix it is, per limit cell,

        rho_f V (H* - A Us)  +  rho_f V A (U_c - Us),                 (1)

    (H*, A of the unconstrained row in constrain(UEqn), H* with the
    neighbour velocities of that call; U_c the velocity of the last
    corrector before correct(U) resets it, so the second term is
    -rho_f V grad p of the final pressure), the residual of the cell's
    unconstrained momentum row at U = Us: rho_f V (u* - Us) A ~
    rho_f V (u* - Us)/dt, the native fluid's reset momentum.  Per blended
    cell it is the relaxation's own force, rho_f V k (U_c - Us).  The
    terms (1) are in N already for a matrix in N (interFoam: rho in the
    matrix), rho_f times them for a kinematic matrix (pimpleFoam).  A
    step without constrain(UEqn) (no matrix forcing) falls back to the
    correct(U) removal below.

    With forcing correct, after every correct(U) it holds
    rho_f (U_before - U_after) V / deltaT of that call, so at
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
            forcing         matrix;    // matrix: constrain(UEqn) + correct(U); correct: correct(U) only
            resetMomentum   last;      // last | sum (resetForce over the step's correctors)
            correctPhi      false;
            storeBeforeReset false;    // also write U.beforeReset (tests)
        }

\*---------------------------------------------------------------------------*/

#ifndef couplerSolidReset_H
#define couplerSolidReset_H

#include "fvOption.H"
#include "volFields.H"
#include "fvMatrices.H"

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
    //- Force the momentum matrix in constrain(UEqn) (else correct(U) only)
    bool matrixForcing_;
    //- Limit rows in incremental form, HbyA = Us + grad(p)/A (kinematic p)
    bool incremental_;
    //- Time index of the last correct(U) (a new step zeroes resetForce)
    label lastTimeIndex_;
    //- Time index of the last constrain(UEqn) (-1: none yet)
    label constrainTimeIndex_;
    //- Per cell, from the last constrain(UEqn): rho_f V (H* - A Us) of the
    //  limit cells [N], Eq. (1) first term
    vectorField matrixForce_;
    //- Per cell: rho_f V A of the limit cells, rho_f V k of the blended
    //  cells [kg/s], the coefficient of U_c - Us in Eq. (1)
    scalarField matrixCoeff_;
    //- Per cell: 1 where constrain(UEqn) set the limit, 0 elsewhere
    scalarField matrixLimit_;

    //- Mass weight w of Eq. (A.3.70) per cell (1 in limit cells, 0 where
    //  alpha = 0); also the fluid density per cell
    void weights(scalarField& w, scalarField& rhoF) const;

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

    //- Force the momentum matrix (forcing matrix): setValues in the limit
    //  cells, implicit relaxation towards Us in the blended cells
    virtual void constrain(fvMatrix<vector>& eqn, const label fieldi);

    virtual void correct(volVectorField& U);

    virtual bool read(const dictionary& dict);
};

} // End namespace fv
} // End namespace Foam

#endif
