# libmozard_c: the C ABI (proto-free-api/include/mozard/c_api.h).
