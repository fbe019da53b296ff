// The ns-3 side of netem/ns3_backend.py (docs/ns3-backend.md): one 802.11 channel of stations with UDP
// sockets, driven from Python on ns-3's virtual time. Compiled at run time by cppyy (ns3 PyPI package).
//
// Node order: the foreground stations 0..n-1 (the run's agents, and the simulator if it has frames to send
// or receive), then the background stations, then the sink of the background traffic (adhoc, only with
// background stations) or the access point (infrastructure).
#include "ns3/boolean.h"
#include "ns3/config.h"
#include "ns3/double.h"
#include "ns3/inet-socket-address.h"
#include "ns3/internet-stack-helper.h"
#include "ns3/ipv4-address-helper.h"
#include "ns3/mobility-helper.h"
#include "ns3/mobility-model.h"
#include "ns3/neighbor-cache-helper.h"
#include "ns3/error-model.h"
#include "ns3/random-variable-stream.h"
#include "ns3/rng-seed-manager.h"
#include "ns3/simulator.h"
#include "ns3/socket.h"
#include "ns3/ssid.h"
#include "ns3/sta-wifi-mac.h"
#include "ns3/string.h"
#include "ns3/traffic-control-helper.h"
#include "ns3/udp-socket-factory.h"
#include "ns3/uinteger.h"
#include "ns3/wifi-helper.h"
#include "ns3/wifi-mac-queue.h"
#include "ns3/wifi-mac.h"
#include "ns3/wifi-net-device.h"
#include "ns3/wifi-phy.h"
#include "ns3/yans-wifi-helper.h"

#include <cstring>
#include <string>
#include <vector>

namespace dmpc_ns3
{
using namespace ns3;

struct Arrival
{
    double t;    // seconds of ns-3 time
    int dst;     // receiving node index
    uint64_t id; // the frame's id (first 8 bytes of its UDP payload)
};

class Channel
{
  public:
    std::vector<Arrival> arrivals;
    uint64_t sent = 0;
    uint64_t backgroundSent = 0;
    bool stopOnRx = true;

    // standard: "b" | "g" | "n"; dataMode / basicMode: ns-3 WifiMode names; infra: through the AP
    void Build(int nStations, int nBackground, bool infra, const std::string& standard,
               const std::string& dataMode, const std::string& basicMode, bool qos, bool shortSlot,
               bool shortGi, uint32_t attempts, uint32_t queuePackets, double txPowerDbm,
               double exponent, double refLossDb, double frameErrorRate, uint32_t seed, uint32_t run)
    {
        RngSeedManager::SetSeed(seed);
        RngSeedManager::SetRun(run);
        // streams are numbered from 0 for every channel: its draws depend on its seed, not on how many
        // channels this process built before it
        RngSeedManager::ResetNextStreamIndex();
        m_n = nStations;
        // no idle sink: a station that only listens costs events and changes nothing on the channel
        const bool sinkOrAp = infra || nBackground > 0;
        m_nodes.Create(nStations + nBackground + (sinkOrAp ? 1 : 0));
        WifiHelper wifi;
        wifi.SetStandard(standard == "b"   ? WIFI_STANDARD_80211b
                         : standard == "g" ? WIFI_STANDARD_80211g
                                           : WIFI_STANDARD_80211n);
        wifi.SetRemoteStationManager("ns3::ConstantRateWifiManager", "DataMode", StringValue(dataMode),
                                     "ControlMode", StringValue(basicMode), "NonUnicastMode",
                                     StringValue(basicMode));
        YansWifiChannelHelper channel;
        channel.SetPropagationDelay("ns3::ConstantSpeedPropagationDelayModel");
        channel.AddPropagationLoss("ns3::LogDistancePropagationLossModel", "Exponent",
                                   DoubleValue(exponent), "ReferenceLoss", DoubleValue(refLossDb));
        YansWifiPhyHelper phy;
        phy.SetChannel(channel.Create());
        phy.Set("TxPowerStart", DoubleValue(txPowerDbm));
        phy.Set("TxPowerEnd", DoubleValue(txPowerDbm));
        if (standard == "n")
        {
            phy.Set("ChannelSettings", StringValue("{1, 20, BAND_2_4GHZ, 0}"));
        }
        WifiMacHelper mac;
        NetDeviceContainer devs;
        NodeContainer stas;
        for (int i = 0; i < nStations + nBackground; ++i)
        {
            stas.Add(m_nodes.Get(i));
        }
        Ssid ssid("dmpc");
        if (infra)
        {
            mac.SetType("ns3::StaWifiMac", "Ssid", SsidValue(ssid), "ActiveProbing", BooleanValue(false),
                        "QosSupported", BooleanValue(qos), "ShortSlotTimeSupported", BooleanValue(shortSlot),
                        "BE_MaxAmpduSize", UintegerValue(0), "BE_MaxAmsduSize", UintegerValue(0),
                        "FrameRetryLimit", UintegerValue(attempts));
        }
        else
        {
            mac.SetType("ns3::AdhocWifiMac", "QosSupported", BooleanValue(qos), "ShortSlotTimeSupported",
                        BooleanValue(shortSlot), "BE_MaxAmpduSize", UintegerValue(0), "BE_MaxAmsduSize",
                        UintegerValue(0), "FrameRetryLimit", UintegerValue(attempts));
        }
        devs.Add(wifi.Install(phy, mac, stas));
        if (infra)
        {
            mac.SetType("ns3::ApWifiMac", "Ssid", SsidValue(ssid), "QosSupported", BooleanValue(qos),
                        "ShortSlotTimeSupported", BooleanValue(shortSlot), "BE_MaxAmpduSize",
                        UintegerValue(0), "BE_MaxAmsduSize", UintegerValue(0), "FrameRetryLimit",
                        UintegerValue(attempts));
        }
        if (sinkOrAp)
        {
            devs.Add(wifi.Install(phy, mac, m_nodes.Get(nStations + nBackground)));
        }
        if (standard == "n")
        {
            Config::Set("/NodeList/*/DeviceList/*/$ns3::WifiNetDevice/HtConfiguration/"
                        "ShortGuardIntervalSupported",
                        BooleanValue(shortGi));
        }
        for (uint32_t i = 0; i < devs.GetN(); ++i)
        {
            Ptr<WifiNetDevice> dev = DynamicCast<WifiNetDevice>(devs.Get(i));
            Ptr<WifiMacQueue> q = dev->GetMac()->GetTxopQueue(qos ? AC_BE : AC_BE_NQOS);
            q->SetMaxSize(QueueSize(QueueSizeUnit::PACKETS, queuePackets));
            q->SetMaxDelay(Seconds(3600)); // no ageing: a frame waits as long as the queue holds it
            if (frameErrorRate > 0.0)
            {
                Ptr<RateErrorModel> em = CreateObject<RateErrorModel>();
                em->SetUnit(RateErrorModel::ERROR_UNIT_PACKET);
                em->SetRate(frameErrorRate);
                dev->GetPhy()->SetPostReceptionErrorModel(em);
            }
        }
        MobilityHelper mobility;
        mobility.SetMobilityModel("ns3::ConstantPositionMobilityModel");
        mobility.Install(m_nodes);
        InternetStackHelper internet;
        internet.Install(m_nodes);
        Ipv4AddressHelper ip;
        ip.SetBase("10.1.0.0", "255.255.0.0");
        m_ifaces = ip.Assign(devs);
        TrafficControlHelper tch;
        tch.Uninstall(devs); // the MAC queue is the interface queue: no queue disc in front of it
        NeighborCacheHelper neighbors;
        neighbors.PopulateNeighborCache(); // static ARP: no ARP exchange on the air
        for (uint32_t i = 0; i < m_nodes.GetN(); ++i)
        {
            Ptr<Socket> s = Socket::CreateSocket(m_nodes.Get(i), UdpSocketFactory::GetTypeId());
            s->Bind(InetSocketAddress(Ipv4Address::GetAny(), kPort));
            s->SetAllowBroadcast(true);
            s->SetRecvCallback(MakeCallback(&Channel::Receive, this));
            m_sockets.push_back(s);
        }
    }

    void SetPosition(int node, double x, double y)
    {
        m_nodes.Get(node)->GetObject<MobilityModel>()->SetPosition(Vector(x, y, 0.0));
    }

    // the position of node at time t (s): scheduled, so frames already sent keep their geometry
    void MovePosition(double t, int node, double x, double y)
    {
        Simulator::Schedule(Delay(t), &Channel::SetPosition, this, node, x, y);
    }

    // one UDP datagram of `bytes` (>= 8) from node src at time t to node dst (-1: subnet broadcast)
    void Send(double t, int src, int dst, uint32_t bytes, uint64_t id)
    {
        Simulator::Schedule(Delay(t), &Channel::DoSend, this, src, dst, bytes, id);
    }

    // Poisson traffic of `bytes`-byte UDP datagrams at `rate` per second from node src to node dst
    void Background(int src, int dst, uint32_t bytes, double rate)
    {
        Ptr<ExponentialRandomVariable> gap = CreateObject<ExponentialRandomVariable>();
        gap->SetAttribute("Mean", DoubleValue(1.0 / rate));
        m_gaps.push_back(gap);
        Simulator::Schedule(Seconds(gap->GetValue()), &Channel::BackgroundFrame, this, src, dst, bytes,
                            m_gaps.size() - 1);
    }

    // run until time t (s) or until the first arrival, whichever is first; returns the arrivals
    size_t RunUntil(double t)
    {
        arrivals.clear();
        EventId stop = Simulator::Schedule(Delay(t), &Channel::StopNow);
        Simulator::Run();
        stop.Cancel();
        return arrivals.size();
    }

    double Now() const
    {
        return Simulator::Now().GetSeconds();
    }

    bool Associated(int node) const
    {
        Ptr<WifiNetDevice> dev = DynamicCast<WifiNetDevice>(m_nodes.Get(node)->GetDevice(0));
        Ptr<StaWifiMac> sta = DynamicCast<StaWifiMac>(dev->GetMac());
        return !sta || sta->IsAssociated();
    }

    void Destroy()
    {
        Simulator::Destroy();
    }

  private:
    static constexpr uint16_t kPort = 9;
    int m_n = 0;
    NodeContainer m_nodes;
    Ipv4InterfaceContainer m_ifaces;
    std::vector<Ptr<Socket>> m_sockets;
    std::vector<Ptr<ExponentialRandomVariable>> m_gaps;

    static void StopNow()
    {
        Simulator::Stop();
    }

    static Time Delay(double t)
    {
        Time d = Seconds(t) - Simulator::Now();
        return d.IsStrictlyPositive() ? d : Time(0);
    }

    void DoSend(int src, int dst, uint32_t bytes, uint64_t id)
    {
        std::vector<uint8_t> buf(bytes < 8 ? 8 : bytes, 0);
        std::memcpy(buf.data(), &id, 8);
        Ptr<Packet> p = Create<Packet>(buf.data(), buf.size());
        Ipv4Address to = dst < 0 ? Ipv4Address("10.1.255.255") : m_ifaces.GetAddress(dst);
        m_sockets[src]->SendTo(p, 0, InetSocketAddress(to, kPort));
        ++sent;
    }

    void BackgroundFrame(int src, int dst, uint32_t bytes, size_t gap)
    {
        Ptr<Packet> p = Create<Packet>(bytes);
        m_sockets[src]->SendTo(p, 0, InetSocketAddress(m_ifaces.GetAddress(dst), kPort));
        ++backgroundSent;
        Simulator::Schedule(Seconds(m_gaps[gap]->GetValue()), &Channel::BackgroundFrame, this, src, dst,
                            bytes, gap);
    }

    void Receive(Ptr<Socket> s)
    {
        int dst = static_cast<int>(s->GetNode()->GetId() - m_nodes.Get(0)->GetId());
        Ptr<Packet> p;
        Address from;
        while ((p = s->RecvFrom(from)))
        {
            if (dst >= m_n || p->GetSize() < 8)
            {
                continue; // background traffic at its sink
            }
            uint64_t id;
            p->CopyData(reinterpret_cast<uint8_t*>(&id), 8);
            arrivals.push_back({Simulator::Now().GetSeconds(), dst, id});
            if (stopOnRx)
            {
                Simulator::Stop();
            }
        }
    }
};
} // namespace dmpc_ns3
