#pragma once
// Data-parallel loops for registration on threads that persist between calls: a registration
// runs a dozen short parallel loops (0.1-0.4 ms each), and starting and joining a std::thread
// for each cost ~5 % of a whole VGICP registration.

#include <cstddef>
#include <functional>

namespace tether::registration {

// Runs body(begin, end, worker) over [0, n) split into up to `threads` contiguous chunks
// (fewer for small n), worker 0 on the calling thread. When another caller's loop occupies the
// pool, this one runs all its chunks on the calling thread instead of waiting: concurrent
// registrations (several trajectories) then do not oversubscribe the cores.
void ParallelFor(size_t n, int threads, const std::function<void(size_t, size_t, int)>& body);

}  // namespace tether::registration
