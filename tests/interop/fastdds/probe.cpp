// A ROS 2 peer on eProsima Fast DDS (ROS 2's default middleware), for mountsim's interop tests.
// It speaks as rmw_fastrtps_cpp would: `rt/` topics, the rosidl DDS type names, XCDR1 little
// endian. One source builds against every Fast DDS the tests use (Debian's 2.9, Jazzy's 2.14 and
// Kilted's 3.2 from the ROS wheels): its type support is written here over the CDR bytes, so it
// needs no fastddsgen (whose output is tied to one Fast CDR major version).
//
//   probe version
//       Prints {"fastdds": "X.Y.Z"}: the version this probe was built against.
//   probe sub --topic rt/mount/force [--type WrenchStamped_|Wrench_] [--best-effort]
//             [--depth N | --keep-all] [--seconds S | --until-quiet Q] [--ready-file F]
//             [--skip S0] [--slow-us N] [--period-ns P] [--domain D]
//       Reads for S seconds after the first sample, or with --until-quiet until no sample has
//       arrived for Q seconds (the whole stream, however far behind the reader fell); creates F
//       when the first sample arrives; prints one JSON line: per frame the count and the samples
//       missing between its first and last stamp (stamps step by P ns), counted from S0 seconds
//       after the first sample.
//   probe pub --topic rt/excitation/torque [--frame drive_unit] [--rate HZ] [--seconds S]
//             [--component 0..5] [--value V] [--sequence 0..5] [--best-effort] [--transient-local]
//             [--domain D]
//       Publishes S·HZ WrenchStamped samples stamped now, V on one component (and with --sequence
//       the sample's number, 1 on, on another); prints how many.
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#if __has_include(<fastdds/rtps/transport/UDPv4TransportDescriptor.hpp>)
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.hpp>
#else
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#endif
#if __has_include(<fastdds/config.hpp>)
#include <fastdds/config.hpp>
#endif
#if __has_include(<fastrtps/config.h>)
#include <fastrtps/config.h>
#endif

#include <dirent.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include <cstring>
#include <vector>

using namespace eprosima::fastdds::dds;

// What differs between the Fast DDS 2 and 3 APIs the probe uses.
#if defined(FASTDDS_VERSION_MAJOR) && FASTDDS_VERSION_MAJOR >= 3
#define PROBE_FASTDDS_VERSION FASTDDS_VERSION_STR
namespace rtps = eprosima::fastdds::rtps;
const ReturnCode_t TAKEN = RETCODE_OK;
bool written(ReturnCode_t rc) { return rc == RETCODE_OK; }
#else
#define PROBE_FASTDDS_VERSION FASTRTPS_VERSION_STR
namespace rtps = eprosima::fastrtps::rtps;
const ReturnCode_t TAKEN = ReturnCode_t::RETCODE_OK;
bool written(bool ok) { return ok; }
#endif

namespace {

// geometry_msgs/msg/WrenchStamped (or, header-less, Wrench): what the probe reads and writes.
struct Stamped {
    int32_t sec = 0;
    uint32_t nanosec = 0;
    std::string frame_id;
    double wrench[6] = {0, 0, 0, 0, 0, 0};  // force x y z, torque x y z
};

// The longest frame id the probe writes or reads: the bound of its serialised size.
constexpr size_t MAX_FRAME = 255;

// XCDR1 little endian, as rmw_fastrtps_cpp and RustDDS put it on the wire: a 4-byte encapsulation
// header, then each member aligned to its size counted from the end of that header.
class Cdr {
public:
    Cdr(unsigned char* data, size_t size) : data_(data), size_(size) {}
    size_t at() const { return at_; }
    bool align(size_t n) {
        size_t body = at_ - 4, pad = (n - body % n) % n;
        if (at_ + pad > size_) return false;
        std::memset(data_ + at_, 0, pad);  // on reading this only clears padding already read
        at_ += pad;
        return true;
    }
    template <class T> bool put(T v) {
        if (!align(sizeof v) || at_ + sizeof v > size_) return false;
        std::memcpy(data_ + at_, &v, sizeof v);
        at_ += sizeof v;
        return true;
    }
    template <class T> bool get(T& v) {
        size_t body = at_ - 4, pad = (sizeof v - body % sizeof v) % sizeof v;
        if (at_ + pad + sizeof v > size_) return false;
        at_ += pad;
        std::memcpy(&v, data_ + at_, sizeof v);
        at_ += sizeof v;
        return true;
    }
    bool put_string(const std::string& s) {
        if (!put(static_cast<uint32_t>(s.size() + 1)) || at_ + s.size() + 1 > size_) return false;
        std::memcpy(data_ + at_, s.c_str(), s.size() + 1);
        at_ += s.size() + 1;
        return true;
    }
    bool get_string(std::string& s) {
        uint32_t n = 0;
        if (!get(n) || n == 0 || n > MAX_FRAME + 1 || at_ + n > size_ || data_[at_ + n - 1] != 0) return false;
        s.assign(reinterpret_cast<const char*>(data_ + at_), n - 1);
        at_ += n;
        return true;
    }
    unsigned char* data_;
    size_t size_, at_ = 4;
};

class WrenchType : public TopicDataType {
public:
    explicit WrenchType(bool stamped) : stamped_(stamped) {
        std::string name = stamped ? "geometry_msgs::msg::dds_::WrenchStamped_" : "geometry_msgs::msg::dds_::Wrench_";
        uint32_t size = static_cast<uint32_t>(4 + (stamped ? 8 + 4 + MAX_FRAME + 1 + 7 : 0) + 48);
#if defined(FASTDDS_VERSION_MAJOR) && FASTDDS_VERSION_MAJOR >= 3
        set_name(name);
        max_serialized_type_size = size;
        is_compute_key_provided = false;
#else
        setName(name.c_str());
        m_typeSize = size;
        m_isGetKeyDefined = false;
#endif
    }

    uint32_t size_of(const Stamped& m) const {
        if (!stamped_) return 4 + 48;
        size_t strings_end = 4 + 8 + 4 + m.frame_id.size() + 1;
        return static_cast<uint32_t>(strings_end + (8 - (strings_end - 4) % 8) % 8 + 48);
    }
    bool encode(const Stamped& m, rtps::SerializedPayload_t& payload) const {
        if (m.frame_id.size() > MAX_FRAME || payload.max_size < size_of(m)) return false;
        Cdr out(payload.data, payload.max_size);
        payload.data[0] = 0x00;
        payload.data[1] = 0x01;  // CDR_LE
        payload.data[2] = payload.data[3] = 0x00;
        bool ok = !stamped_ || (out.put(m.sec) && out.put(m.nanosec) && out.put_string(m.frame_id));
        for (double v : m.wrench) ok = ok && out.put(v);
        payload.encapsulation = CDR_LE;
        payload.length = static_cast<uint32_t>(out.at());
        return ok;
    }
    bool decode(rtps::SerializedPayload_t& payload, Stamped& m) const {
        // Little endian only: what ROS 2 on x86 and RustDDS send.
        if (payload.length < 4 || payload.data[1] != 0x01) return false;
        Cdr in(payload.data, payload.length);
        bool ok = !stamped_ || (in.get(m.sec) && in.get(m.nanosec) && in.get_string(m.frame_id));
        for (double& v : m.wrench) ok = ok && in.get(v);
        return ok;
    }

#if defined(FASTDDS_VERSION_MAJOR) && FASTDDS_VERSION_MAJOR >= 3
    bool serialize(const void* const data, rtps::SerializedPayload_t& payload, DataRepresentationId_t) override {
        return encode(*static_cast<const Stamped*>(data), payload);
    }
    bool deserialize(rtps::SerializedPayload_t& payload, void* data) override {
        return decode(payload, *static_cast<Stamped*>(data));
    }
    uint32_t calculate_serialized_size(const void* const data, DataRepresentationId_t) override {
        return size_of(*static_cast<const Stamped*>(data));
    }
    void* create_data() override { return new Stamped(); }
    void delete_data(void* data) override { delete static_cast<Stamped*>(data); }
    bool compute_key(rtps::SerializedPayload_t&, rtps::InstanceHandle_t&, bool) override { return false; }
    bool compute_key(const void* const, rtps::InstanceHandle_t&, bool) override { return false; }
#else
    bool serialize(void* data, rtps::SerializedPayload_t* payload) override {
        return encode(*static_cast<Stamped*>(data), *payload);
    }
    bool deserialize(rtps::SerializedPayload_t* payload, void* data) override {
        return decode(*payload, *static_cast<Stamped*>(data));
    }
    std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
        return [this, data]() { return size_of(*static_cast<Stamped*>(data)); };
    }
    void* createData() override { return new Stamped(); }
    void deleteData(void* data) override { delete static_cast<Stamped*>(data); }
    bool getKey(void*, rtps::InstanceHandle_t*, bool) override { return false; }
#endif

private:
    bool stamped_;
};

}  // namespace

namespace {

struct Options {
    std::string mode, topic = "rt/mount/force", type = "WrenchStamped_", frame = "drive_unit";
    std::string ready_file;
    bool reliable = true, keep_all = false, transient_local = false;
    int depth = 10, domain = 0, component = 5, sequence = -1;
    double seconds = 5.0, rate = 1000.0, value = 1.0;
    long slow_us = 0, period_ns = 250000;
    double skip = 0.0, until_quiet = 0.0;
};

Options parse(int argc, char** argv) {
    Options o;
    if (argc < 2) {
        std::fprintf(stderr, "usage: probe version|sub|pub [options]\n");
        std::exit(2);
    }
    o.mode = argv[1];
    for (int i = 2; i < argc; ++i) {
        std::string a = argv[i];
        auto next = [&]() -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "%s needs a value\n", a.c_str());
                std::exit(2);
            }
            return argv[++i];
        };
        if (a == "--topic") o.topic = next();
        else if (a == "--type") o.type = next();
        else if (a == "--frame") o.frame = next();
        else if (a == "--best-effort") o.reliable = false;
        else if (a == "--keep-all") o.keep_all = true;
        else if (a == "--transient-local") o.transient_local = true;
        else if (a == "--depth") o.depth = std::stoi(next());
        else if (a == "--domain") o.domain = std::stoi(next());
        else if (a == "--component") o.component = std::stoi(next());
        else if (a == "--sequence") o.sequence = std::stoi(next());
        else if (a == "--seconds") o.seconds = std::stod(next());
        else if (a == "--rate") o.rate = std::stod(next());
        else if (a == "--value") o.value = std::stod(next());
        else if (a == "--slow-us") o.slow_us = std::stol(next());
        else if (a == "--skip") o.skip = std::stod(next());
        else if (a == "--until-quiet") o.until_quiet = std::stod(next());
        else if (a == "--ready-file") o.ready_file = next();
        else if (a == "--period-ns") o.period_ns = std::stol(next());
        else {
            std::fprintf(stderr, "unknown option %s\n", a.c_str());
            std::exit(2);
        }
    }
    return o;
}

double now_s() {
    using namespace std::chrono;
    return duration<double>(steady_clock::now().time_since_epoch()).count();
}

struct Frame {
    long long count = 0, missing = 0, first = -1, last = -1, out_of_order = 0;
    std::string gaps;  // the first gaps: "ms after the first sample:samples missing"
    int gaps_listed = 0;
};

// What the reader's own DDS says happened to it (matches, QoS refusals, samples lost or
// rejected), with seconds since the reader was created: printed with the JSON line, so that a
// test that fails shows whether Fast DDS itself lost the match or the samples.
class Events : public DataReaderListener {
public:
    explicit Events(double t0) : t0_(t0) {}
    void on_subscription_matched(DataReader*, const SubscriptionMatchedStatus& s) override {
        add("matched current " + std::to_string(s.current_count) + " (" + std::to_string(s.current_count_change) + ")");
    }
    void on_requested_incompatible_qos(DataReader*, const RequestedIncompatibleQosStatus& s) override {
        add("incompatible qos policy " + std::to_string(s.last_policy_id));
    }
    void on_sample_lost(DataReader*, const SampleLostStatus& s) override {
        if (s.total_count_change > 0 && lost_reports_++ < 20) add("sample lost, total " + std::to_string(s.total_count));
    }
    void on_sample_rejected(DataReader*, const SampleRejectedStatus& s) override {
        if (rejected_reports_++ < 20) add("sample rejected, reason " + std::to_string(s.last_reason) + ", total " + std::to_string(s.total_count));
    }
    void on_liveliness_changed(DataReader*, const LivelinessChangedStatus& s) override {
        add("liveliness alive " + std::to_string(s.alive_count) + " not alive " + std::to_string(s.not_alive_count));
    }
    std::string json() {
        std::lock_guard<std::mutex> lock(mutex_);
        std::string out = "[";
        for (size_t i = 0; i < events_.size(); ++i) out += (i ? ", \"" : "\"") + events_[i] + "\"";
        return out + "]";
    }

private:
    void add(const std::string& what) {
        char at[32];
        std::snprintf(at, sizeof at, "%.3f s: ", now_s() - t0_);
        std::lock_guard<std::mutex> lock(mutex_);
        events_.push_back(at + what);
    }
    double t0_;
    int lost_reports_ = 0, rejected_reports_ = 0;
    std::mutex mutex_;
    std::vector<std::string> events_;
};

// Datagrams the kernel dropped because one of this process's UDP sockets had a full receive
// buffer (the `drops` column of /proc/net/udp for the sockets among our file descriptors): what
// a reader that did not keep up with its own socket lost before DDS saw it.
long long socket_drops() {
    std::set<std::string> inodes;
    if (DIR* fds = opendir("/proc/self/fd")) {
        while (dirent* e = readdir(fds)) {
            char link[64] = {0};
            std::string path = std::string("/proc/self/fd/") + e->d_name;
            ssize_t n = readlink(path.c_str(), link, sizeof link - 1);
            std::string target(link, n > 0 ? static_cast<size_t>(n) : 0);
            if (target.rfind("socket:[", 0) == 0) inodes.insert(target.substr(8, target.size() - 9));
        }
        closedir(fds);
    }
    long long drops = 0;
    for (const char* table : {"/proc/net/udp", "/proc/net/udp6"}) {
        std::ifstream in(table);
        std::string line;
        std::getline(in, line);  // the header
        while (std::getline(in, line)) {
            std::istringstream fields(line);
            std::vector<std::string> f;
            for (std::string w; fields >> w;) f.push_back(w);
            if (f.size() >= 13 && inodes.count(f[9])) drops += std::stoll(f[12]);
        }
    }
    return drops;
}

int subscribe(const Options& o, DomainParticipant* participant) {
    TypeSupport type(new WrenchType(o.type != "Wrench_"));
    type.register_type(participant);
    Topic* topic = participant->create_topic(o.topic, type.get_type_name(), TOPIC_QOS_DEFAULT);
    Subscriber* subscriber = participant->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    DataReaderQos qos = DATAREADER_QOS_DEFAULT;
    qos.reliability().kind = o.reliable ? RELIABLE_RELIABILITY_QOS : BEST_EFFORT_RELIABILITY_QOS;
    qos.durability().kind = VOLATILE_DURABILITY_QOS;
    if (o.keep_all) {
        qos.history().kind = KEEP_ALL_HISTORY_QOS;
        // Keep-all means room for what waits for repair: with Fast DDS's default limit of 5 000
        // samples (0.4 s of the node's stream) a reader that a busy machine held back rejected
        // what arrived meanwhile, had it resent, and fell further behind.
        qos.resource_limits().max_samples = 200000;
        qos.resource_limits().max_samples_per_instance = 200000;
    } else {
        qos.history().kind = KEEP_LAST_HISTORY_QOS;
        qos.history().depth = o.depth;
        // Room for the whole depth: Fast DDS's default resource limit is 5 000 samples, and a
        // deeper history would reject what arrives while repair is owed.
        qos.resource_limits().max_samples = std::max(qos.resource_limits().max_samples, o.depth);
        qos.resource_limits().max_samples_per_instance = o.depth;
    }
    Events events(now_s());
    // Loss is what best effort means, and a callback per lost sample costs its receive thread.
    StatusMask mask = StatusMask::subscription_matched() << StatusMask::requested_incompatible_qos()
                      << StatusMask::liveliness_changed();
    if (o.reliable) mask << StatusMask::sample_lost() << StatusMask::sample_rejected();
    DataReader* reader = subscriber->create_datareader(topic, qos, &events, mask);
    if (reader == nullptr) {
        std::fprintf(stderr, "could not create the reader\n");
        return 1;
    }
    std::map<std::string, Frame> frames;
    long long received = 0;
    double first_at = -1, last_at = -1, max_arrival_gap = 0, end = now_s() + 30.0;
    bool started = false;
    Stamped stamped;
    SampleInfo info;
    while (now_s() < end) {
        if (!reader->wait_for_unread_message(Duration_t(0, 20000000))) {
            if (started && o.until_quiet > 0 && now_s() - last_at > o.until_quiet) break;
            continue;
        }
        while (reader->take_next_sample(&stamped, &info) == TAKEN) {
            if (!info.valid_data) continue;
            double t = now_s();
            if (!started) {
                started = true;
                first_at = t;
                // Draining has no fixed end; 10 minutes bounds a stream that never goes quiet.
                end = t + (o.until_quiet > 0 ? 600.0 : o.seconds);
                if (!o.ready_file.empty()) std::fclose(std::fopen(o.ready_file.c_str(), "w"));
            } else if (t - last_at > max_arrival_gap) {
                max_arrival_gap = t - last_at;
            }
            last_at = t;
            ++received;
            if (o.type != "Wrench_" && t - first_at >= o.skip) {
                long long ns = static_cast<long long>(stamped.sec) * 1000000000LL + stamped.nanosec;
                Frame& f = frames[stamped.frame_id];
                if (f.count > 0) {
                    long long step = ns - f.last;
                    if (step <= 0) ++f.out_of_order;
                    else {
                        long long gap = (step + o.period_ns / 2) / o.period_ns - 1;
                        f.missing += gap;
                        if (gap > 0 && f.gaps_listed++ < 8) {
                            f.gaps += (f.gaps.empty() ? "" : " ") + std::to_string((f.last - f.first) / 1000000) + "ms:" +
                                      std::to_string(gap);
                        }
                    }
                } else {
                    f.first = ns;
                }
                if (ns > f.last) f.last = ns;
                ++f.count;
            }
            if (o.slow_us > 0) std::this_thread::sleep_for(std::chrono::microseconds(o.slow_us));
            if (now_s() >= end) break;
        }
    }
    std::printf("{\"fastdds\": \"%s\", \"received\": %lld, \"seconds\": %.3f, \"max_arrival_gap_ms\": %.3f, "
                "\"frames\": {",
                PROBE_FASTDDS_VERSION, received, started ? last_at - first_at : 0.0, 1e3 * max_arrival_gap);
    bool comma = false;
    for (const auto& [name, f] : frames) {
        std::printf("%s\"%s\": {\"count\": %lld, \"missing\": %lld, \"out_of_order\": %lld, \"first_ns\": %lld, "
                    "\"last_ns\": %lld, \"gaps\": \"%s\"}",
                    comma ? ", " : "", name.c_str(), f.count, f.missing, f.out_of_order, f.first, f.last, f.gaps.c_str());
        comma = true;
    }
    reader->set_listener(nullptr);
    SampleLostStatus lost_status;
    SampleRejectedStatus rejected_status;
    reader->get_sample_lost_status(lost_status);
    reader->get_sample_rejected_status(rejected_status);
    std::printf("}, \"dds_lost\": %d, \"dds_rejected\": %u, \"socket_drops\": %lld, \"events\": %s}\n",
                lost_status.total_count, rejected_status.total_count, socket_drops(), events.json().c_str());
    std::fflush(stdout);
    return 0;
}

int publish(const Options& o, DomainParticipant* participant) {
    TypeSupport type(new WrenchType(true));
    type.register_type(participant);
    Topic* topic = participant->create_topic(o.topic, type.get_type_name(), TOPIC_QOS_DEFAULT);
    Publisher* publisher = participant->create_publisher(PUBLISHER_QOS_DEFAULT);
    DataWriterQos qos = DATAWRITER_QOS_DEFAULT;
    qos.reliability().kind = o.reliable ? RELIABLE_RELIABILITY_QOS : BEST_EFFORT_RELIABILITY_QOS;
    qos.durability().kind = o.transient_local ? TRANSIENT_LOCAL_DURABILITY_QOS : VOLATILE_DURABILITY_QOS;
    qos.history().kind = KEEP_LAST_HISTORY_QOS;
    qos.history().depth = o.transient_local ? 1 : 100;
    DataWriter* writer = publisher->create_datawriter(topic, qos);
    if (writer == nullptr) {
        std::fprintf(stderr, "could not create the writer\n");
        return 1;
    }
    // Wait for the node's reader, as a ROS 2 publisher's user would before sending commands.
    PublicationMatchedStatus matched;
    for (double give_up = now_s() + 20.0; now_s() < give_up; std::this_thread::sleep_for(std::chrono::milliseconds(10))) {
        writer->get_publication_matched_status(matched);
        if (matched.current_count > 0) break;
    }
    if (matched.current_count == 0) {
        std::fprintf(stderr, "no reader matched\n");
        return 1;
    }
    // Matched on this side; the node's best-effort reader drops what comes before it has matched
    // this writer on its side (CI once lost the first samples with 200 ms here).
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    long long total = static_cast<long long>(o.seconds * o.rate), sent = 0;
    auto start = std::chrono::steady_clock::now();
    for (long long i = 0; i < total; ++i) {
        std::this_thread::sleep_until(start + std::chrono::nanoseconds(static_cast<long long>(1e9 * i / o.rate)));
        Stamped m;
        auto wall = std::chrono::system_clock::now().time_since_epoch();
        long long ns = std::chrono::duration_cast<std::chrono::nanoseconds>(wall).count();
        m.sec = static_cast<int32_t>(ns / 1000000000LL);
        m.nanosec = static_cast<uint32_t>(ns % 1000000000LL);
        m.frame_id = o.frame;
        m.wrench[o.component % 6] = o.value;
        if (o.sequence >= 0) m.wrench[o.sequence % 6] = static_cast<double>(i + 1);
        sent += written(writer->write(&m)) ? 1 : 0;
    }
    // Let reliable repair finish before the writer goes away.
    writer->wait_for_acknowledgments(Duration_t(2, 0));
    std::printf("{\"sent\": %lld}\n", sent);
    std::fflush(stdout);
    return 0;
}


}  // namespace

int main(int argc, char** argv) {
    Options o = parse(argc, argv);
    if (o.mode == "version") {
        std::printf("{\"fastdds\": \"%s\"}\n", PROBE_FASTDDS_VERSION);
        return 0;
    }
    // UDP only: the node speaks nothing else, and Fast DDS versions that meet in one /dev/shm
    // segment abort (2.9 asserts on a 2.14 segment's layout), which no test of the node is about.
    DomainParticipantQos participant_qos = PARTICIPANT_QOS_DEFAULT;
    participant_qos.transport().use_builtin_transports = false;
    participant_qos.transport().user_transports.push_back(
        std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>());
    DomainParticipant* participant =
        DomainParticipantFactory::get_instance()->create_participant(o.domain, participant_qos);
    if (participant == nullptr) {
        std::fprintf(stderr, "could not create the participant\n");
        return 1;
    }
    int rc = o.mode == "sub"     ? subscribe(o, participant)
             : o.mode == "pub"   ? publish(o, participant)
                                 : 2;
    participant->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(participant);
    return rc;
}
