/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin
\*---------------------------------------------------------------------------*/

#include "couplerExchange.H"
#include "couplerFields.H"
#include "fvc.H"
#include "linear.H"
#include "labelIOList.H"
#include "turbulentTransportModel.H"
#include "addToRunTimeSelectionTable.H"

#include <sstream>
#include <unistd.h>

namespace Foam
{
namespace functionObjects
{
    defineTypeNameAndDebug(couplerExchange, 0);
    addToRunTimeSelectionTable(functionObject, couplerExchange, dictionary);
}
}


namespace
{
    double since(std::chrono::steady_clock::time_point t0)
    {
        return std::chrono::duration<double>
        (
            std::chrono::steady_clock::now() - t0
        ).count();
    }

    template<class Type>
    std::pair<const char*, size_t> bytesOf(const Foam::List<Type>& f)
    {
        return {reinterpret_cast<const char*>(f.cdata()), f.size()*sizeof(Type)};
    }
}


Foam::tmp<Foam::volScalarField>
Foam::functionObjects::couplerExchange::fluidDensity() const
{
    if (mesh_.foundObject<volScalarField>("rho"))
    {
        return tmp<volScalarField>::New(mesh_.lookupObject<volScalarField>("rho"));
    }
    return tmp<volScalarField>::New
    (
        IOobject("rhoFluid", mesh_.time().timeName(), mesh_),
        mesh_,
        dimensionedScalar("rhoFluid", dimDensity, rhoFluid_)
    );
}


Foam::tmp<Foam::volVectorField>
Foam::functionObjects::couplerExchange::forceDensity() const
{
    const volScalarField& p = mesh_.lookupObject<volScalarField>(pName_);

    // Gauss-linear gradient, free of the case's scheme choices.
    tmp<volVectorField> tf
    (
        -fvc::surfaceIntegrate(mesh_.Sf()*linearInterpolate(p))
    );
    volVectorField& f = tf.ref();
    if (p.dimensions() != dimPressure)
    {
        f *= dimensionedScalar("rhoFluid", dimDensity, rhoFluid_);  // kinematic p
    }

    typedef incompressible::turbulenceModel icoTurbModel;
    if (mesh_.foundObject<icoTurbModel>(icoTurbModel::propertiesName))
    {
        const icoTurbModel& turb =
            mesh_.lookupObject<icoTurbModel>(icoTurbModel::propertiesName);
        const volScalarField rho(fluidDensity());
        const volSymmTensorField tau(rho*turb.devReff());
        // div(2 mu_eff S) = -div(rho devReff) for div U = 0.
        f.primitiveFieldRef() -= fvc::surfaceIntegrate
        (
            mesh_.Sf() & linearInterpolate(tau)
        )().primitiveField();
    }
    return tf;
}


Foam::label Foam::functionObjects::couplerExchange::fieldWidth
(
    const word& fieldName
) const
{
    if (fieldName == "forceDensity")
    {
        return 3;
    }
    if (fieldName == "rho" || mesh_.foundObject<volScalarField>(fieldName))
    {
        return 1;
    }
    if (mesh_.foundObject<volVectorField>(fieldName))
    {
        return 3;
    }
    FatalErrorInFunction
        << "couplerExchange " << name() << ": field '" << fieldName
        << "' is neither a volScalarField nor a volVectorField here"
        << " (valid: forceDensity, rho and the solver's fields)"
        << exit(FatalError);
    return 0;
}


void Foam::functionObjects::couplerExchange::receiveSolid()
{
    couplerChannel::message msg = channel_->receive();
    if (msg.type == couplerChannel::STOP)
    {
        Info<< type() << " " << name() << ": stop requested at time "
            << mesh_.time().timeName() << ": writing and ending" << endl;
        stopped_ = true;
        const_cast<Time&>(mesh_.time()).writeAndEnd();
        return;
    }
    if (msg.type != couplerChannel::SOLID)
    {
        FatalErrorInFunction
            << "coupler exchange: expected SOLID or STOP, got message type "
            << msg.type << exit(FatalError);
    }
    volScalarField& alpha = coupler::alphaSolid(mesh_);
    volVectorField& Us = coupler::solidVelocity(mesh_);
    const size_t n = size_t(mesh_.nCells());
    const size_t expected = n*sizeof(scalar)*4;
    if (msg.data.size() != expected)
    {
        FatalErrorInFunction
            << "coupler exchange: SOLID carries " << msg.data.size()
            << " bytes, expected " << expected << " (alpha + Us for "
            << n << " cells)" << exit(FatalError);
    }
    std::memcpy(alpha.primitiveFieldRef().data(), msg.data.data(), n*sizeof(scalar));
    std::memcpy
    (
        reinterpret_cast<char*>(Us.primitiveFieldRef().data()),
        msg.data.data() + n*sizeof(scalar),
        3*n*sizeof(scalar)
    );
    alpha.correctBoundaryConditions();
    Us.correctBoundaryConditions();
}


Foam::functionObjects::couplerExchange::couplerExchange
(
    const word& name,
    const Time& runTime,
    const dictionary& dict
)
:
    fvMeshFunctionObject(name, runTime, dict),
    fields_(),
    pName_("p"),
    rhoFluid_(998.2),
    stopped_(false),
    ended_(false),
    exchangeSeconds_(0)
{
    read(dict);

    const word transport = dict.get<word>("transport");
    const fileName address = dict.getOrDefault<fileName>("address", fileName());
    const label port = dict.getOrDefault<label>("port", 0);
    const scalar timeout = dict.getOrDefault<scalar>("timeout", 30);
    const label peerPid = dict.getOrDefault<label>("peerPid", 0);
    if ((transport == "unix" || transport == "file") && address.empty())
    {
        FatalIOErrorInFunction(dict)
            << "couplerExchange " << name << ": transport " << transport
            << " needs 'address'" << exit(FatalIOError);
    }
    if (transport == "tcp" && (port <= 0 || port > 65535))
    {
        FatalIOErrorInFunction(dict)
            << "couplerExchange " << name << ": transport tcp needs 'port' in"
            << " 1..65535, got " << port << exit(FatalIOError);
    }

    coupler::alphaSolid(mesh_);
    coupler::solidVelocity(mesh_);

    channel_.reset
    (
        new couplerChannel
        (
            transport, address, int(port), Pstream::myProcNo(),
            double(timeout), long(peerPid)
        )
    );
    channel_->open();

    // Global cell index of each local cell.
    const label n = mesh_.nCells();
    List<int64_t> globalCell(n);
    if (Pstream::parRun())
    {
        labelIOList addressing
        (
            IOobject
            (
                "cellProcAddressing",
                mesh_.facesInstance(),
                polyMesh::meshSubDir,
                mesh_,
                IOobject::MUST_READ,
                IOobject::NO_WRITE,
                false
            )
        );
        forAll(addressing, i)
        {
            globalCell[i] = addressing[i];
        }
    }
    else
    {
        forAll(globalCell, i)
        {
            globalCell[i] = i;
        }
    }

    std::ostringstream meta;
    meta << "version 1 rank " << Pstream::myProcNo()
         << " nProcs " << Pstream::nProcs()
         << " nCells " << n
         << " nGlobalCells " << returnReduce(n, sumOp<label>())
         << " pid " << ::getpid()
         << " time " << mesh_.time().value()
         << " fields";
    for (const word& f : fields_)
    {
        meta << " " << f << ":" << fieldWidth(f);
    }
    const vectorField& C = mesh_.C().primitiveField();
    const scalarField& V = mesh_.V().field();
    channel_->send
    (
        couplerChannel::HELLO,
        meta.str(),
        {bytesOf(C), bytesOf(V), bytesOf(globalCell)}
    );
    receiveSolid();
    lastReturn_ = std::chrono::steady_clock::now();
}


bool Foam::functionObjects::couplerExchange::read(const dictionary& dict)
{
    fvMeshFunctionObject::read(dict);
    fields_ = dict.getOrDefault<wordList>
    (
        "fields",
        wordList({"p", "U", "rho", "forceDensity"})
    );
    pName_ = dict.getOrDefault<word>("p", "p");
    rhoFluid_ = dict.getOrDefault<scalar>("rhoFluid", 998.2);
    return true;
}


bool Foam::functionObjects::couplerExchange::execute()
{
    if (stopped_ || ended_)
    {
        return true;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const double stepSeconds = std::chrono::duration<double>(t0 - lastReturn_).count();

    // Keep the tmp fields alive while they are sent.
    std::vector<tmp<volScalarField>> scalars;
    std::vector<tmp<volVectorField>> vectors;
    std::vector<std::pair<const char*, size_t>> parts;
    for (const word& name : fields_)
    {
        if (name == "forceDensity")
        {
            vectors.push_back(forceDensity());
            parts.push_back(bytesOf(vectors.back()().primitiveField()));
        }
        else if (name == "rho")
        {
            scalars.push_back(fluidDensity());
            parts.push_back(bytesOf(scalars.back()().primitiveField()));
        }
        else if (mesh_.foundObject<volScalarField>(name))
        {
            parts.push_back(bytesOf(mesh_.lookupObject<volScalarField>(name).primitiveField()));
        }
        else
        {
            parts.push_back(bytesOf(mesh_.lookupObject<volVectorField>(name).primitiveField()));
        }
    }
    std::ostringstream meta;
    meta.precision(17);
    meta << "time " << mesh_.time().value()
         << " deltaT " << mesh_.time().deltaTValue()
         << " timeIndex " << mesh_.time().timeIndex()
         << " stepSeconds " << stepSeconds
         << " exchangeSeconds " << exchangeSeconds_;
    channel_->send(couplerChannel::STATE, meta.str(), parts);
    receiveSolid();
    lastReturn_ = std::chrono::steady_clock::now();
    exchangeSeconds_ = since(t0);
    return true;
}


bool Foam::functionObjects::couplerExchange::write()
{
    return true;
}


bool Foam::functionObjects::couplerExchange::end()
{
    if (!stopped_ && !ended_ && channel_)
    {
        std::ostringstream meta;
        meta.precision(17);
        meta << "time " << mesh_.time().value();
        channel_->send(couplerChannel::END, meta.str(), {});
        ended_ = true;
    }
    if (channel_)
    {
        channel_->close();
    }
    return true;
}
