/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin
\*---------------------------------------------------------------------------*/

#include "couplerSolidReset.H"
#include "couplerFields.H"
#include "fvMesh.H"
#include "surfaceFields.H"
#include "surfaceInterpolate.H"
#include "addToRunTimeSelectionTable.H"

namespace Foam
{
namespace fv
{
    defineTypeNameAndDebug(couplerSolidReset, 0);
    addToRunTimeSelectionTable(option, couplerSolidReset, dictionary);
}
}


Foam::fv::couplerSolidReset::couplerSolidReset
(
    const word& name,
    const word& modelType,
    const dictionary& dict,
    const fvMesh& mesh
)
:
    option(name, modelType, dict, mesh),
    rhoSolid_(2650),
    rhoFluid_(998.2),
    correctPhi_(false),
    storeBeforeReset_(false),
    limit_(false),
    limitField_(false),
    sumMomentum_(false),
    lastTimeIndex_(-1)
{
    fieldNames_ = wordList(1, word("U"));
    applied_.setSize(1, false);
    read(dict);
    // Create (or read) the imposed fields now, so they exist from step one.
    coupler::alphaSolid(mesh_);
    coupler::solidVelocity(mesh_);
    coupler::solidDensity(mesh_);
    coupler::solidLimit(mesh_);
    coupler::resetForce(mesh_);
}


bool Foam::fv::couplerSolidReset::read(const dictionary& dict)
{
    if (!option::read(dict))
    {
        return false;
    }
    rhoSolid_ = coeffs_.getOrDefault<scalar>("rhoSolid", 2650);
    rhoFluid_ = coeffs_.getOrDefault<scalar>("rhoFluid", 998.2);
    correctPhi_ = coeffs_.getOrDefault<Switch>("correctPhi", false);
    storeBeforeReset_ = coeffs_.getOrDefault<Switch>("storeBeforeReset", false);
    const word reset = coeffs_.getOrDefault<word>("reset", "blend");
    if (reset != "blend" && reset != "limit" && reset != "field")
    {
        FatalIOErrorInFunction(coeffs_)
            << "couplerSolidReset " << name_ << ": reset '" << reset
            << "' unknown (valid: blend limit field)" << exit(FatalIOError);
    }
    limit_ = (reset == "limit");
    limitField_ = (reset == "field");
    const word momentum = coeffs_.getOrDefault<word>("resetMomentum", "last");
    if (momentum != "last" && momentum != "sum")
    {
        FatalIOErrorInFunction(coeffs_)
            << "couplerSolidReset " << name_ << ": resetMomentum '" << momentum
            << "' unknown (valid: last sum)" << exit(FatalIOError);
    }
    sumMomentum_ = (momentum == "sum");
    fieldNames_ = wordList(1, coeffs_.getOrDefault<word>("U", "U"));
    applied_.setSize(1, false);
    if (rhoSolid_ <= 0 || rhoFluid_ <= 0)
    {
        FatalIOErrorInFunction(coeffs_)
            << "couplerSolidReset " << name_
            << ": rhoSolid and rhoFluid must be > 0 (kg/m3)"
            << exit(FatalIOError);
    }
    return true;
}


void Foam::fv::couplerSolidReset::correct(volVectorField& U)
{
    const volScalarField& alpha = coupler::alphaSolid(mesh_);
    const volVectorField& Us = coupler::solidVelocity(mesh_);

    const bool hasRho = mesh_.foundObject<volScalarField>("rho");
    const scalarField* rhoPtr =
        hasRho ? &mesh_.lookupObject<volScalarField>("rho").primitiveField() : nullptr;

    if (storeBeforeReset_)
    {
        const word name(U.name() + ".beforeReset");
        if (!mesh_.foundObject<volVectorField>(name))
        {
            volVectorField* copy = new volVectorField
            (
                IOobject
                (
                    name,
                    mesh_.time().timeName(),
                    mesh_,
                    IOobject::NO_READ,
                    IOobject::AUTO_WRITE
                ),
                U
            );
            copy->store();
        }
        volVectorField& before =
            const_cast<volVectorField&>(mesh_.lookupObject<volVectorField>(name));
        before.primitiveFieldRef() = U.primitiveField();
    }

    const scalarField& a = alpha.primitiveField();
    const vectorField& us = Us.primitiveField();
    const scalarField& rhoS = coupler::solidDensity(mesh_).primitiveField();
    const scalarField& lim = coupler::solidLimit(mesh_).primitiveField();
    vectorField& u = U.primitiveFieldRef();
    vectorField& removed = coupler::resetForce(mesh_).primitiveFieldRef();
    const scalarField& V = mesh_.V().field();
    const scalar dt = mesh_.time().deltaTValue();
    const label timeIndex = mesh_.time().timeIndex();
    if (!sumMomentum_ || timeIndex != lastTimeIndex_)
    {
        removed = Zero;
    }
    lastTimeIndex_ = timeIndex;

    // Mass weight of the solid, w = rho_s alpha / (rho_s alpha + rho_f (1 - alpha)):
    // Eq. (A.3.70) is u = w us + (1 - w) u; the momentum taken out of the cell is
    // rho_f (u_before - u_after) V / dt [N].
    scalarField w(a.size(), Zero);
    forAll(u, celli)
    {
        const scalar ac = a[celli];
        if (ac > 0)
        {
            const scalar rhoF = rhoPtr ? (*rhoPtr)[celli] : rhoFluid_;
            const scalar ms = (rhoS[celli] > 0 ? rhoS[celli] : rhoSolid_)*ac;
            const scalar mf = rhoF*(1 - ac);
            const bool full = limit_ || (limitField_ && lim[celli] > 0.5);
            w[celli] = full ? 1 : ms/(ms + mf);
            const vector after = w[celli]*us[celli] + (1 - w[celli])*u[celli];
            removed[celli] += rhoF*(u[celli] - after)*V[celli]/dt;
            u[celli] = after;
        }
    }
    U.correctBoundaryConditions();
    if (storeBeforeReset_)
    {
        // Tests compare it with rho_f (U.beforeReset - U) V / dt from the written fields.
        coupler::resetForce(mesh_).writeOpt() = IOobject::AUTO_WRITE;
    }

    if (correctPhi_ && mesh_.foundObject<surfaceScalarField>("phi"))
    {
        surfaceScalarField& phi =
            const_cast<surfaceScalarField&>
            (
                mesh_.lookupObject<surfaceScalarField>("phi")
            );
        const labelUList& own = mesh_.owner();
        const labelUList& nei = mesh_.neighbour();
        const vectorField& Sf = mesh_.Sf().primitiveField();
        scalarField& phiI = phi.primitiveFieldRef();
        forAll(phiI, facei)
        {
            const label o = own[facei];
            const label n = nei[facei];
            const scalar wf = 0.5*(w[o] + w[n]);
            if (wf > 0)
            {
                // Mass-weighted face velocity of the solid: wf usf.
                const vector wusf = 0.5*(w[o]*us[o] + w[n]*us[n]);
                phiI[facei] = (1 - wf)*phiI[facei] + (wusf & Sf[facei]);
            }
        }
    }
}
