/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin
\*---------------------------------------------------------------------------*/

#include "couplerExchange.H"
#include "couplerFields.H"
#include "fvc.H"
#include "linear.H"
#include "Map.H"
#include "labelIOList.H"
#include "turbulentTransportModel.H"
#include "addToRunTimeSelectionTable.H"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <sstream>
#include <unistd.h>
#include <fcntl.h>
#include <sys/mman.h>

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


void Foam::functionObjects::couplerExchange::solidForceDensity
(
    List<int64_t>& solidCells,
    List<vector>& force
) const
{
    // Thesis Eq. (A.3.43): f = -grad p + div(2 mu_eff S), evaluated only in the
    // cells that the solid covers (alpha.solid > 0): the fluid force on a grain
    // is sum alpha f V over them.  Gauss-linear discretisation, as fvc::grad and
    // fvc::div with linear interpolation, but local: the cost scales with the
    // solid cells, not with the mesh.
    const scalarField& a = coupler::alphaSolid(mesh_).primitiveField();
    const volScalarField& p = mesh_.lookupObject<volScalarField>(pName_);
    const volVectorField& U = mesh_.lookupObject<volVectorField>("U");
    const scalar pScale = p.dimensions() == dimPressure ? 1.0 : rhoFluid_;

    const labelUList& own = mesh_.owner();
    const labelUList& nei = mesh_.neighbour();
    const scalarField& w = mesh_.weights().primitiveField();
    const vectorField& Sf = mesh_.Sf().primitiveField();
    const cellList& cells = mesh_.cells();
    const scalarField& V = mesh_.V().field();
    const polyBoundaryMesh& patches = mesh_.boundaryMesh();
    const label nInternal = mesh_.nInternalFaces();

    // Dynamic viscosity mu_eff = rho nu_eff per cell.
    tmp<volScalarField> tnuEff;
    typedef incompressible::turbulenceModel icoTurbModel;
    if (mesh_.foundObject<icoTurbModel>(icoTurbModel::propertiesName))
    {
        tnuEff = mesh_.lookupObject<icoTurbModel>(icoTurbModel::propertiesName).nuEff();
    }
    const bool hasRho = mesh_.foundObject<volScalarField>("rho");
    const volScalarField* rhoPtr = hasRho ? &mesh_.lookupObject<volScalarField>("rho") : nullptr;
    auto muCell = [&](label c) -> scalar
    {
        const scalar nu = tnuEff.valid() ? tnuEff().primitiveField()[c] : nuFluid_;
        return (rhoPtr ? rhoPtr->primitiveField()[c] : rhoFluid_)*nu;
    };
    auto muPatch = [&](label patchi, label i) -> scalar
    {
        const scalar nu = tnuEff.valid() ? tnuEff().boundaryField()[patchi][i] : nuFluid_;
        return (rhoPtr ? rhoPtr->boundaryField()[patchi][i] : rhoFluid_)*nu;
    };

    DynamicList<label> solid(a.size()/8 + 1);
    forAll(a, c)
    {
        if (a[c] > 0)
        {
            solid.append(c);
        }
    }

    // Gauss-linear grad(U) in the solid cells and their face neighbours.
    Map<tensor> gradU(4*solid.size() + 1);
    auto cellGradU = [&](label c) -> tensor
    {
        auto iter = gradU.cfind(c);
        if (iter.found())
        {
            return *iter;
        }
        tensor g(Zero);
        for (const label f : cells[c])
        {
            if (f < nInternal)
            {
                const vector Uf = w[f]*U[own[f]] + (1 - w[f])*U[nei[f]];
                g += (own[f] == c ? 1.0 : -1.0)*(Sf[f]*Uf);
            }
            else
            {
                const label patchi = patches.whichPatch(f);
                const fvPatchVectorField& Up = U.boundaryField()[patchi];
                if (Up.size())
                {
                    const label i = f - patches[patchi].start();
                    g += mesh_.Sf().boundaryField()[patchi][i]*Up[i];
                }
            }
        }
        g /= V[c];
        gradU.insert(c, g);
        return g;
    };

    solidCells.setSize(solid.size());
    force.setSize(solid.size());
    forAll(solid, k)
    {
        const label c = solid[k];
        const tensor gc = cellGradU(c);
        vector gradP(Zero);
        vector divTau(Zero);
        for (const label f : cells[c])
        {
            if (f < nInternal)
            {
                const label o = own[f];
                const label n = nei[f];
                const scalar sign = (o == c ? 1.0 : -1.0);
                const scalar pf = w[f]*p[o] + (1 - w[f])*p[n];
                const tensor gf = w[f]*cellGradU(o) + (1 - w[f])*cellGradU(n);
                const scalar muf = w[f]*muCell(o) + (1 - w[f])*muCell(n);
                gradP += sign*Sf[f]*pf;
                divTau += sign*(Sf[f] & (muf*(gf + gf.T())));
            }
            else
            {
                const label patchi = patches.whichPatch(f);
                const fvPatchScalarField& pp = p.boundaryField()[patchi];
                if (!pp.size())
                {
                    continue;  // empty patch (2-D case)
                }
                const label i = f - patches[patchi].start();
                const vector& S = mesh_.Sf().boundaryField()[patchi][i];
                gradP += S*pp[i];
                // Face gradient: the cell's, with its normal part from snGrad.
                const vector nf = S/mag(S);
                const vector snGradU =
                    (U.boundaryField()[patchi][i] - U[c])
                   *mesh_.deltaCoeffs().boundaryField()[patchi][i];
                const tensor gf = gc + nf*(snGradU - (nf & gc));
                divTau += S & (muPatch(patchi, i)*(gf + gf.T()));
            }
        }
        solidCells[k] = c;
        // Kinematic p (no gravity in the solver): add the hydrostatic part
        // -grad p_h = -rho_f g that the solver's p does not hold.
        const vector hydrostatic = pScale == 1.0 ? vector::zero : -rhoFluid_*gravity_;
        force[k] = (-pScale*gradP + divTau)/V[c] + hydrostatic;
    }
}


Foam::label Foam::functionObjects::couplerExchange::fieldWidth
(
    const word& fieldName
) const
{
    if (fieldName == "forceDensity" || fieldName == "resetForce")
    {
        return -3;  // sparse: only the cells with alpha.solid > 0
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


namespace
{
    //- "key value" words of a message's meta text
    std::map<std::string, std::string> parseMeta(const std::string& text)
    {
        std::map<std::string, std::string> out;
        std::istringstream in(text);
        std::string key, value;
        while (in >> key)
        {
            if (!(in >> value))
            {
                value.clear();
            }
            out[key] = value;
        }
        return out;
    }
}


void Foam::functionObjects::couplerExchange::receiveSolid()
{
    // Answer WRITE and FIELDS until the solid of the next step (or STOP) comes.
    while (true)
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
        if (msg.type == couplerChannel::WRITE)
        {
            Time& runTime = const_cast<Time&>(mesh_.time());
            runTime.writeNow();
            std::ostringstream meta;
            meta.precision(17);
            meta << "time " << runTime.value() << " timeName " << runTime.timeName()
                 << " timeIndex " << runTime.timeIndex()
                 << " deltaT " << runTime.deltaTValue();
            channel_->send(couplerChannel::WRITTEN, meta.str(), {});
            continue;
        }
        if (msg.type == couplerChannel::FIELDS)
        {
            sendOutputFields();
            continue;
        }
        if (msg.type != couplerChannel::SOLID)
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: expected SOLID, STOP, WRITE or FIELDS, got message type "
                << msg.type << exit(FatalError);
        }
        applySolid(msg);
        return;
    }
}


void Foam::functionObjects::couplerExchange::sendOutputFields()
{
    std::vector<std::pair<const char*, size_t>> parts;
    std::ostringstream meta;
    meta << "fields";
    for (const word& f : outputFields_)
    {
        if (mesh_.foundObject<volScalarField>(f))
        {
            parts.push_back(bytesOf(mesh_.lookupObject<volScalarField>(f).primitiveField()));
            meta << " " << f << ":1";
        }
        else if (mesh_.foundObject<volVectorField>(f))
        {
            parts.push_back(bytesOf(mesh_.lookupObject<volVectorField>(f).primitiveField()));
            meta << " " << f << ":3";
        }
        // a field the solver does not have (nut without LES) is left out: the
        // orchestrator fills its default
    }
    channel_->send(couplerChannel::FIELDS_DATA, meta.str(), parts);
}


void Foam::functionObjects::couplerExchange::applySolid
(
    const couplerChannel::message& msg
)
{
    const std::map<std::string, std::string> meta = parseMeta(msg.meta);
    auto flag = [&](const char* key) -> int
    {
        auto it = meta.find(key);
        return it == meta.end() ? -1 : std::atoi(it->second.c_str());
    };
    auto dtIter = meta.find("deltaT");
    auto untilIter = meta.find("until");
    hasUntil_ = false;
    untilDeltaT_ = -1;
    if (untilIter != meta.end())
    {
        const double until = std::strtod(untilIter->second.c_str(), nullptr);
        if (!std::isfinite(until) || !(until > mesh_.time().value()))
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: SOLID asks to step until " << untilIter->second.c_str()
                << " (must be a finite time after " << mesh_.time().value() << " s)"
                << exit(FatalError);
        }
        hasUntil_ = true;
        until_ = until;
    }
    if (dtIter != meta.end())
    {
        const double dt = std::strtod(dtIter->second.c_str(), nullptr);
        if (!(dt > 0) || !std::isfinite(dt))
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: SOLID asks for deltaT " << dtIter->second.c_str()
                << " (must be a finite number > 0 s)" << exit(FatalError);
        }
        if (hasUntil_)
        {
            untilDeltaT_ = dt;  // the fixed step of the until-stepping
        }
        else
        {
            // No adjustment to write times: the step is exactly what was asked.
            const_cast<Time&>(mesh_.time()).setDeltaT(dt, false);
        }
    }
    if (hasUntil_)
    {
        Time& runTime = const_cast<Time&>(mesh_.time());
        const scalar dt = untilDeltaT_ > 0 ? untilDeltaT_ : runTime.deltaTValue();
        runTime.setDeltaT(landing(runTime.value(), dt), false);
    }
    // Sparse: count m, then m local cell indices (int64), m alpha, m Us, and
    // (meta "density 1") m solid densities [kg/m3], (meta "limit 1") m
    // limit flags; every other cell is fluid (alpha = 0, Us = 0, rho.solid = 0,
    // limit.solid = 0).  Without "density" in the meta (older ends) the
    // densities are there when the size says so.
    volScalarField& alpha = coupler::alphaSolid(mesh_);
    volVectorField& Us = coupler::solidVelocity(mesh_);
    volScalarField& rhoSolid = coupler::solidDensity(mesh_);
    volScalarField& limitSolid = coupler::solidLimit(mesh_);
    const label n = mesh_.nCells();
    int64_t m = -1;
    if (msg.data.size() >= sizeof(int64_t))
    {
        std::memcpy(&m, msg.data.data(), sizeof(int64_t));
    }
    const size_t cells = size_t(m < 0 ? 0 : m);
    const size_t expected = sizeof(int64_t) + cells*(sizeof(int64_t) + 4*sizeof(scalar));
    bool withDensity = flag("density") > 0;
    const bool withLimit = flag("limit") > 0;
    if (flag("density") < 0 && !withLimit)
    {
        withDensity = m > 0 && msg.data.size() == expected + cells*sizeof(scalar);
    }
    const size_t total =
        expected + cells*sizeof(scalar)*(size_t(withDensity) + size_t(withLimit));
    if (m < 0 || m > n || msg.data.size() != total)
    {
        FatalError.throwExceptions(false);
        FatalErrorInFunction
            << "coupler exchange: SOLID of " << msg.data.size()
            << " bytes does not hold a solid of " << m << " cells out of "
            << n << exit(FatalError);
    }
    const char* cursor = msg.data.data() + sizeof(int64_t);
    std::vector<int64_t> cellsIn(m);
    std::memcpy(cellsIn.data(), cursor, m*sizeof(int64_t));
    cursor += m*sizeof(int64_t);
    std::vector<scalar> alphaIn(m);
    std::memcpy(alphaIn.data(), cursor, m*sizeof(scalar));
    cursor += m*sizeof(scalar);
    std::vector<vector> usIn(m);
    std::memcpy(static_cast<void*>(usIn.data()), cursor, m*sizeof(vector));
    cursor += m*sizeof(vector);
    std::vector<scalar> rhoIn(withDensity ? m : 0);
    if (withDensity)
    {
        std::memcpy(rhoIn.data(), cursor, m*sizeof(scalar));
        cursor += m*sizeof(scalar);
    }
    std::vector<scalar> limitIn(withLimit ? m : 0);
    if (withLimit)
    {
        std::memcpy(limitIn.data(), cursor, m*sizeof(scalar));
    }

    scalarField& a = alpha.primitiveFieldRef();
    vectorField& us = Us.primitiveFieldRef();
    scalarField& rs = rhoSolid.primitiveFieldRef();
    scalarField& ls = limitSolid.primitiveFieldRef();
    a = 0;
    us = Zero;
    rs = 0;
    ls = 0;
    for (int64_t k = 0; k < m; ++k)
    {
        const int64_t c = cellsIn[k];
        if (c < 0 || c >= n)
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: SOLID names cell " << c << " of a mesh of "
                << n << " cells" << exit(FatalError);
        }
        a[c] = alphaIn[k];
        us[c] = usIn[k];
        if (withDensity)
        {
            rs[c] = rhoIn[k];
        }
        if (withLimit)
        {
            ls[c] = limitIn[k];
        }
    }
    alpha.correctBoundaryConditions();
    Us.correctBoundaryConditions();
    rhoSolid.correctBoundaryConditions();
    limitSolid.correctBoundaryConditions();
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
    nuFluid_(1.004e-6),
    stopped_(false),
    ended_(false),
    shm_(nullptr),
    shmBytes_(0),
    exchangeSeconds_(0),
    waitSeconds_(0),
    sendSeconds_(0),
    token_(),
    outputFields_(),
    gravity_(Zero),
    hasUntil_(false),
    until_(0),
    untilDeltaT_(-1)
{
    read(dict);

    FatalIOError.throwExceptions(false);
    const word transport = dict.get<word>("transport");
    const fileName address = dict.getOrDefault<fileName>("address", fileName());
    const label port = dict.getOrDefault<label>("port", 0);
    const scalar timeout = dict.getOrDefault<scalar>("timeout", 30);
    const label peerPid = dict.getOrDefault<label>("peerPid", 0);
    // Configuration errors end the run (see couplerChannel::fail).
    FatalError.throwExceptions(false);
    FatalIOError.throwExceptions(false);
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
    coupler::solidDensity(mesh_);
    coupler::solidLimit(mesh_);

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

    // Optional shared-memory payload: the state's arrays go through a mapped
    // file, the socket or the message file carries only the header and meta
    // (one wake-up of the peer, no 1 MB file written and read per step).
    const fileName shmPrefix = dict.getOrDefault<fileName>("sharedMemory", fileName());
    if (!shmPrefix.empty())
    {
        size_t bytes = 8 + 32*size_t(n);
        for (const word& f : fields_)
        {
            bytes += 8*size_t(n)*size_t(mag(fieldWidth(f)));
        }
        shmPath_ = shmPrefix + "." + std::to_string(Pstream::myProcNo());
        const int fd = ::open(shmPath_.c_str(), O_RDWR | O_CREAT | O_TRUNC, 0600);
        if (fd < 0 || ::ftruncate(fd, off_t(bytes)) != 0)
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: cannot create shared memory " << shmPath_.c_str()
                << exit(FatalError);
        }
        void* map = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        ::close(fd);
        if (map == MAP_FAILED)
        {
            FatalError.throwExceptions(false);
            FatalErrorInFunction
                << "coupler exchange: cannot map shared memory " << shmPath_.c_str()
                << exit(FatalError);
        }
        shm_ = static_cast<char*>(map);
        shmBytes_ = bytes;
    }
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
    meta.precision(17);  // the start time of a restart must come back exactly
    meta << "version 1 rank " << Pstream::myProcNo()
         << " nProcs " << Pstream::nProcs()
         << " nCells " << n
         << " nGlobalCells " << returnReduce(n, sumOp<label>())
         << " pid " << ::getpid()
         << " time " << mesh_.time().value();
    if (!token_.empty())
    {
        meta << " token " << token_.c_str();
    }
    if (shm_)
    {
        meta << " shm " << shmPath_ << " shmBytes " << shmBytes_;
    }
    meta << " fields";
    for (const word& f : fields_)
    {
        const label width = fieldWidth(f);
        meta << " " << f << ":" << mag(width) << (width < 0 ? "s" : "");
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
    nuFluid_ = dict.getOrDefault<scalar>("nuFluid", 1.004e-6);
    token_ = dict.getOrDefault<word>("token", word());
    outputFields_ = dict.getOrDefault<wordList>("outputFields", wordList());
    gravity_ = dict.getOrDefault<vector>("gravity", vector::zero);
    return true;
}


Foam::scalar Foam::functionObjects::couplerExchange::landing
(
    scalar t,
    scalar dt
) const
{
    // the last step before until_ ends on it (no sliver step after it)
    return t + dt*(1 + 1e-6) >= until_ ? until_ - t : dt;
}


bool Foam::functionObjects::couplerExchange::adjustTimeStep()
{
    // Called at the end of Time::adjustDeltaT (adjustTimeStep yes): the
    // solver's Courant step, shortened where it would pass until_.
    if (hasUntil_ && !stopped_ && !ended_)
    {
        Time& runTime = const_cast<Time&>(mesh_.time());
        const scalar dt = runTime.deltaTValue();
        const scalar capped = landing(runTime.value(), dt);
        if (capped < dt)
        {
            runTime.setDeltaT(capped, false);
        }
    }
    return true;
}


bool Foam::functionObjects::couplerExchange::execute()
{
    if (stopped_ || ended_)
    {
        return true;
    }
    if (hasUntil_)
    {
        Time& runTime = const_cast<Time&>(mesh_.time());
        const scalar t = runTime.value();
        const scalar dt = untilDeltaT_ > 0 ? untilDeltaT_ : runTime.deltaTValue();
        if (t < until_ - 1e-9*dt)
        {
            // not there yet: the next step, no exchange
            runTime.setDeltaT(landing(t, dt), false);
            return true;
        }
        hasUntil_ = false;  // reached: send the state, wait for the next order
    }
    const auto t0 = std::chrono::steady_clock::now();
    const double stepSeconds = std::chrono::duration<double>(t0 - lastReturn_).count();

    // Keep the computed fields alive while they are sent.
    std::vector<tmp<volScalarField>> scalars;
    List<int64_t> solidCells;
    List<vector> force;
    int64_t nSolid = 0;
    List<int64_t> resetCells;
    List<vector> resetValues;
    int64_t nReset = 0;
    std::vector<std::pair<const char*, size_t>> parts;
    for (const word& name : fields_)
    {
        if (name == "forceDensity")
        {
            solidForceDensity(solidCells, force);
            nSolid = solidCells.size();
            parts.push_back({reinterpret_cast<const char*>(&nSolid), sizeof(nSolid)});
            parts.push_back(bytesOf(solidCells));
            parts.push_back(bytesOf(force));
        }
        else if (name == "resetForce")
        {
            // the cells of the step just taken's solid (alpha.solid is not yet replaced)
            const scalarField& a = coupler::alphaSolid(mesh_).primitiveField();
            const vectorField& r = coupler::resetForce(mesh_).primitiveField();
            DynamicList<int64_t> cellsOut(a.size()/8 + 1);
            DynamicList<vector> valuesOut(a.size()/8 + 1);
            forAll(a, c)
            {
                if (a[c] > 0)
                {
                    cellsOut.append(c);
                    valuesOut.append(r[c]);
                }
            }
            resetCells.transfer(cellsOut);
            resetValues.transfer(valuesOut);
            nReset = resetCells.size();
            parts.push_back({reinterpret_cast<const char*>(&nReset), sizeof(nReset)});
            parts.push_back(bytesOf(resetCells));
            parts.push_back(bytesOf(resetValues));
        }
        else if (name == "rho" && mesh_.foundObject<volScalarField>("rho"))
        {
            parts.push_back(bytesOf(mesh_.lookupObject<volScalarField>("rho").primitiveField()));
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
    const double computeSeconds = since(t0);
    const auto tc = std::chrono::steady_clock::now();
    std::ostringstream meta;
    meta.precision(17);
    meta << "time " << mesh_.time().value()
         << " computeSeconds " << computeSeconds
         << " deltaT " << mesh_.time().deltaTValue()
         << " timeIndex " << mesh_.time().timeIndex()
         << " stepSeconds " << stepSeconds
         << " exchangeSeconds " << exchangeSeconds_
         << " waitSeconds " << waitSeconds_
         << " sendSeconds " << sendSeconds_;
    if (mesh_.foundObject<volScalarField>("nut"))
    {
        // for the orchestrator's viscous step limit (nu + nu_t)
        meta << " nutMax " << gMax(mesh_.lookupObject<volScalarField>("nut").primitiveField());
    }
    if (shm_)
    {
        size_t offset = 0;
        for (const auto& p : parts)
        {
            std::memcpy(shm_ + offset, p.first, p.second);
            offset += p.second;
        }
        meta << " shmData " << offset;
        channel_->send(couplerChannel::STATE, meta.str(), {});
    }
    else
    {
        channel_->send(couplerChannel::STATE, meta.str(), parts);
    }
    const auto tSent = std::chrono::steady_clock::now();
    sendSeconds_ = std::chrono::duration<double>(tSent - tc).count();
    receiveSolid();
    lastReturn_ = std::chrono::steady_clock::now();
    exchangeSeconds_ = since(t0);
    waitSeconds_ = std::chrono::duration<double>(lastReturn_ - tSent).count();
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
    if (shm_)
    {
        ::munmap(shm_, shmBytes_);
        shm_ = nullptr;
    }
    return true;
}
