/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin
\*---------------------------------------------------------------------------*/

#include "couplerSolidReset.H"
#include "couplerFields.H"
#include "fvMesh.H"
#include "surfaceFields.H"
#include "surfaceInterpolate.H"
#include "fvcGrad.H"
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
    matrixForcing_(true),
    incremental_(true),
    lastTimeIndex_(-1),
    constrainTimeIndex_(-1),
    matrixForce_(mesh.nCells(), Zero),
    matrixCoeff_(mesh.nCells(), Zero),
    matrixLimit_(mesh.nCells(), Zero)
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
    const word forcing = coeffs_.getOrDefault<word>("forcing", "matrix");
    if (forcing != "matrix" && forcing != "correct")
    {
        FatalIOErrorInFunction(coeffs_)
            << "couplerSolidReset " << name_ << ": forcing '" << forcing
            << "' unknown (valid: matrix correct)" << exit(FatalIOError);
    }
    matrixForcing_ = (forcing == "matrix");
    incremental_ = coeffs_.getOrDefault<Switch>("incremental", true);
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


void Foam::fv::couplerSolidReset::weights
(
    scalarField& w,
    scalarField& rhoF
) const
{
    const scalarField& a = coupler::alphaSolid(mesh_).primitiveField();
    const scalarField& rhoS = coupler::solidDensity(mesh_).primitiveField();
    const scalarField& lim = coupler::solidLimit(mesh_).primitiveField();
    const bool hasRho = mesh_.foundObject<volScalarField>("rho");
    const scalarField* rhoPtr =
        hasRho ? &mesh_.lookupObject<volScalarField>("rho").primitiveField() : nullptr;

    // Mass weight of the solid, w = rho_s alpha / (rho_s alpha + rho_f (1 - alpha)),
    // Eq. (A.3.70): u = w us + (1 - w) u; w = 1 in the cells that take the limit.
    w.setSize(a.size());
    rhoF.setSize(a.size());
    w = Zero;
    forAll(a, celli)
    {
        rhoF[celli] = rhoPtr ? (*rhoPtr)[celli] : rhoFluid_;
        const scalar ac = a[celli];
        if (ac > 0)
        {
            const scalar ms = (rhoS[celli] > 0 ? rhoS[celli] : rhoSolid_)*ac;
            const scalar mf = rhoF[celli]*(1 - ac);
            const bool full = limit_ || (limitField_ && lim[celli] > 0.5);
            w[celli] = full ? 1 : ms/(ms + mf);
        }
    }
}


void Foam::fv::couplerSolidReset::constrain
(
    fvMatrix<vector>& eqn,
    const label
)
{
    if (!matrixForcing_)
    {
        return;
    }
    const vectorField& us = coupler::solidVelocity(mesh_).primitiveField();
    const scalarField& V = mesh_.V().field();
    scalarField w, rhoF;
    weights(w, rhoF);

    matrixForce_ = Zero;
    matrixCoeff_ = Zero;
    matrixLimit_ = Zero;
    constrainTimeIndex_ = mesh_.time().timeIndex();

    label nFull = 0;
    bool any = false;
    forAll(w, celli)
    {
        if (w[celli] > 0)
        {
            any = true;
            if (w[celli] >= 1)
            {
                ++nFull;
            }
        }
    }
    // A() and H() talk to the processor neighbours: every rank takes them or none.
    if (!returnReduce(any, orOp<bool>()))
    {
        return;
    }

    // A kinematic matrix (pimpleFoam: m4/s2) is scaled by rho_f to N; one with rho
    // in it (interFoam: N) is not.
    const bool dynamic = (eqn.dimensions() == dimForce);

    // The unconstrained row's A = D/V and H = (b - sum_nb a_nb U_nb)/V, before any change.
    const scalarField A(eqn.A()().primitiveField());
    const vectorField H(eqn.H()().primitiveField());

    // Incremental limit rows on a kinematic matrix: grad(p^n), the start-of-step pressure
    // the predictor uses (pimpleFoam's fvc::grad(p)).
    const bool incremental =
        incremental_ && !dynamic && mesh_.foundObject<volScalarField>("p");
    vectorField gradP;
    if (incremental)
    {
        gradP = fvc::grad(mesh_.lookupObject<volScalarField>("p"))().primitiveField();
    }

    labelList fullCells(nFull);
    vectorField fullValues(nFull);
    nFull = 0;
    scalarField& diag = eqn.diag();
    vectorField& source = eqn.source();
    forAll(w, celli)
    {
        const scalar wc = w[celli];
        if (wc <= 0)
        {
            continue;
        }
        const scalar scale = dynamic ? 1 : rhoF[celli];
        if (wc >= 1)
        {
            // Eq. (1), first term: the residual of the unconstrained row at U = Us.
            matrixForce_[celli] = scale*V[celli]*(H[celli] - A[celli]*us[celli]);
            if (incremental)
            {
                matrixForce_[celli] -= scale*V[celli]*gradP[celli];
            }
            matrixCoeff_[celli] = scale*V[celli]*A[celli];
            matrixLimit_[celli] = 1;
            fullCells[nFull] = celli;
            fullValues[nFull] = us[celli];
            ++nFull;
        }
        else
        {
            // Implicit relaxation k (Us - U) with k = A w/(1 - w): HbyA is Eq. (A.3.70)
            // applied to H/A.
            const scalar k = A[celli]*wc/(1 - wc);
            diag[celli] += k*V[celli];
            source[celli] += k*V[celli]*us[celli];
            matrixCoeff_[celli] = scale*V[celli]*k;
        }
    }
    if (nFull)
    {
        eqn.setValues(fullCells, fullValues);
        if (incremental)
        {
            // after setValues (which sets source = diag Us): H = A Us + grad p^n in the row only;
            // the neighbours keep Us as their fixed neighbour value
            forAll(fullCells, i)
            {
                const label celli = fullCells[i];
                source[celli] += V[celli]*gradP[celli];
            }
        }
    }
}


void Foam::fv::couplerSolidReset::correct(volVectorField& U)
{
    const volScalarField& alpha = coupler::alphaSolid(mesh_);
    const volVectorField& Us = coupler::solidVelocity(mesh_);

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

    const vectorField& us = Us.primitiveField();
    vectorField& u = U.primitiveFieldRef();
    vectorField& removed = coupler::resetForce(mesh_).primitiveFieldRef();
    const scalarField& V = mesh_.V().field();
    const scalar dt = mesh_.time().deltaTValue();
    const label timeIndex = mesh_.time().timeIndex();
    const bool newStep = (timeIndex != lastTimeIndex_);
    lastTimeIndex_ = timeIndex;
    // The matrix was forced in this step: Eq. (1); else the removal of correct(U).
    const bool matrix = matrixForcing_ && constrainTimeIndex_ == timeIndex;
    if (!sumMomentum_ || newStep)
    {
        removed = Zero;
        if (matrix)
        {
            removed = matrixForce_;
        }
    }

    scalarField w, rhoF;
    weights(w, rhoF);
    forAll(u, celli)
    {
        if (alpha[celli] <= 0 || w[celli] <= 0)
        {
            continue;
        }
        if (matrix)
        {
            // Eq. (1), second term (limit cells, then reset to Us) or the blended
            // cell's relaxation force (the matrix already blended it).
            removed[celli] += matrixCoeff_[celli]*(u[celli] - us[celli]);
            if (matrixLimit_[celli] > 0.5)
            {
                u[celli] = us[celli];
            }
        }
        else
        {
            // rho_f (u_before - u_after) V / dt [N], Eq. (A.3.70) on the corrected U.
            const vector after = w[celli]*us[celli] + (1 - w[celli])*u[celli];
            removed[celli] += rhoF[celli]*(u[celli] - after)*V[celli]/dt;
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
