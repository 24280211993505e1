/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin
\*---------------------------------------------------------------------------*/

#include "couplerFields.H"
#include "fvMesh.H"
#include "zeroGradientFvPatchFields.H"

const Foam::word Foam::coupler::alphaSolidName("alpha.solid");
const Foam::word Foam::coupler::solidVelocityName("Us");
const Foam::word Foam::coupler::solidDensityName("rho.solid");
const Foam::word Foam::coupler::solidLimitName("limit.solid");
const Foam::word Foam::coupler::resetForceName("resetForce");


namespace
{
    template<class Type>
    Foam::GeometricField<Type, Foam::fvPatchField, Foam::volMesh>& lookupOrRead
    (
        const Foam::fvMesh& mesh,
        const Foam::word& name,
        const Foam::dimensionSet& dims
    )
    {
        typedef Foam::GeometricField<Type, Foam::fvPatchField, Foam::volMesh>
            fieldType;

        if (mesh.foundObject<fieldType>(name))
        {
            return const_cast<fieldType&>(mesh.lookupObject<fieldType>(name));
        }

        Foam::IOobject io
        (
            name,
            mesh.time().timeName(),
            mesh,
            Foam::IOobject::MUST_READ,
            Foam::IOobject::AUTO_WRITE
        );

        fieldType* fld = nullptr;
        if (io.typeHeaderOk<fieldType>(true))
        {
            fld = new fieldType(io, mesh);
        }
        else
        {
            io.readOpt() = Foam::IOobject::NO_READ;
            fld = new fieldType
            (
                io,
                mesh,
                Foam::dimensioned<Type>(name, dims, Foam::Zero),
                Foam::zeroGradientFvPatchField<Type>::typeName
            );
        }
        fld->store();
        return *fld;
    }
}


Foam::volScalarField& Foam::coupler::alphaSolid(const fvMesh& mesh)
{
    return lookupOrRead<scalar>(mesh, alphaSolidName, dimless);
}


Foam::volVectorField& Foam::coupler::solidVelocity(const fvMesh& mesh)
{
    return lookupOrRead<vector>(mesh, solidVelocityName, dimVelocity);
}


Foam::volScalarField& Foam::coupler::solidDensity(const fvMesh& mesh)
{
    return lookupOrRead<scalar>(mesh, solidDensityName, dimDensity);
}


Foam::volScalarField& Foam::coupler::solidLimit(const fvMesh& mesh)
{
    return lookupOrRead<scalar>(mesh, solidLimitName, dimless);
}


Foam::volVectorField& Foam::coupler::resetForce(const fvMesh& mesh)
{
    typedef Foam::volVectorField fieldType;
    if (mesh.foundObject<fieldType>(resetForceName))
    {
        return const_cast<fieldType&>(mesh.lookupObject<fieldType>(resetForceName));
    }
    fieldType* fld = new fieldType
    (
        IOobject
        (
            resetForceName,
            mesh.time().timeName(),
            mesh,
            IOobject::NO_READ,
            IOobject::NO_WRITE
        ),
        mesh,
        dimensionedVector(resetForceName, dimForce, Zero),
        zeroGradientFvPatchField<vector>::typeName
    );
    fld->store();
    return *fld;
}
