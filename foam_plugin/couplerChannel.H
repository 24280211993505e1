/*---------------------------------------------------------------------------*\
    coupler: moving-bed flume -- OpenFOAM plugin

Class
    Foam::couplerChannel

Description
    One rank's connection to the Python orchestrator (coupler.foam.exchange).

    Transports: a Unix socket (transport unix; address <path>), TCP on
    127.0.0.1 only (transport tcp; port <n>), or files in a folder
    (transport file; address <dir>) with a write-then-rename handshake; a
    wait sleeps on an inotify watch of the folder (woken by the rename),
    with a 2 ms re-check for file systems that send no events (NFS), and
    falls back to short polling where inotify is missing.

    A message is a 16-byte header -- uint32 magic 0x52504C43 ("CLPR" little
    endian), uint32 type, uint64 payload bytes -- then the payload:
    uint64 meta bytes, the meta text ("key value" words), then raw
    little-endian arrays.  Every wait is bounded by the timeout: a dead or
    silent peer ends OpenFOAM with a FatalError naming the cause.

\*---------------------------------------------------------------------------*/

#ifndef couplerChannel_H
#define couplerChannel_H

#include <string>
#include <vector>
#include <cstdint>

namespace Foam
{

class couplerChannel
{
public:

    enum messageType : uint32_t
    {
        HELLO = 1,
        STATE = 2,
        END = 3,
        WRITTEN = 4,      //!< reply to WRITE: the time folder written
        FIELDS_DATA = 5,  //!< reply to FIELDS: the output fields, all cells
        SOLID = 10,
        STOP = 11,
        WRITE = 12,       //!< write the time folder now (checkpoint)
        FIELDS = 13       //!< send the output fields now
    };

    struct message
    {
        uint32_t type = 0;
        std::string meta;
        std::vector<char> data;
    };

private:

    std::string transport_;
    std::string address_;
    int port_;
    int rank_;
    double timeout_;
    long peerPid_;
    int fd_;
    int watchFd_;
    uint64_t sendSeq_;
    uint64_t recvSeq_;

    void fail(const std::string& what) const;
    void sendAll(const char* buf, size_t n);
    void recvAll(char* buf, size_t n);
    bool peerAlive() const;
    std::string fileName(const char* direction, uint64_t seq) const;
    void waitForFile(const std::string& name);

public:

    couplerChannel
    (
        const std::string& transport,
        const std::string& address,
        int port,
        int rank,
        double timeout,
        long peerPid
    );

    ~couplerChannel();

    //- Connect (sockets: retry until the timeout; files: check the folder)
    void open();

    //- Send one message: meta text and the concatenated arrays
    void send
    (
        uint32_t type,
        const std::string& meta,
        const std::vector<std::pair<const char*, size_t>>& parts
    );

    //- Receive one message (blocks at most the timeout)
    message receive();

    void close();
};

} // End namespace Foam

#endif
