#include "common/auth/access_policy.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace tether::auth {
namespace {

using ::testing::HasSubstr;

TEST(AccessPolicy, TokensNameIdentitiesAndRolesNestPerMapPattern) {
  auto policy = AccessPolicy::FromJson(R"({
    "tokens": [{"identity": "robot-a", "token": "aaaaaaaaaaaaaaaaaaaa"},
               {"identity": "ops", "token": "bbbbbbbbbbbbbbbbbbbb"}],
    "grants": [{"identity": "robot-a", "maps": "fleet-*", "role": "write"},
               {"identity": "robot-a", "maps": "lab", "role": "read"},
               {"identity": "ops", "maps": "*", "role": "admin"}]})");
  ASSERT_TRUE(policy.ok()) << policy.status();
  EXPECT_EQ(policy->IdentityOfToken("aaaaaaaaaaaaaaaaaaaa"), "robot-a");
  EXPECT_EQ(policy->IdentityOfToken("aaaaaaaaaaaaaaaaaaab"), std::nullopt);
  EXPECT_EQ(policy->IdentityOfToken(""), std::nullopt);
  EXPECT_TRUE(policy->Allows("robot-a", "fleet-1", Role::kRead));
  EXPECT_TRUE(policy->Allows("robot-a", "fleet-1", Role::kWrite));
  EXPECT_FALSE(policy->Allows("robot-a", "fleet-1", Role::kAdmin));
  EXPECT_TRUE(policy->Allows("robot-a", "lab", Role::kRead));
  EXPECT_FALSE(policy->Allows("robot-a", "lab", Role::kWrite));
  EXPECT_FALSE(policy->Allows("robot-a", "other", Role::kRead)) << "default deny";
  EXPECT_TRUE(policy->Allows("ops", "anything", Role::kAdmin));
  EXPECT_FALSE(policy->Allows("nobody", "lab", Role::kRead));
}

TEST(AccessPolicy, BadPoliciesAreRefusedWithTheirReason) {
  const auto reason = [](const char* json) { return std::string(AccessPolicy::FromJson(json).status().message()); };
  EXPECT_THAT(reason("not json"), HasSubstr("not a JSON object"));
  EXPECT_THAT(reason(R"({"tokens": []})"), HasSubstr("needs a \"grants\" list"));
  EXPECT_THAT(reason(R"({"tokens": [{"identity": "a", "token": "short"}], "grants": []})"),
              HasSubstr("shorter than 16"));
  EXPECT_THAT(reason(R"({"tokens": [{"identity": "a", "token": "aaaaaaaaaaaaaaaaaaaa"},
                                    {"identity": "b", "token": "aaaaaaaaaaaaaaaaaaaa"}], "grants": []})"),
              HasSubstr("share a token"));
  EXPECT_THAT(reason(R"({"tokens": [{"identity": "cert:x", "token": "aaaaaaaaaaaaaaaaaaaa"}], "grants": []})"),
              HasSubstr("come from certificates"));
  EXPECT_THAT(reason(R"({"grants": [{"identity": "a", "maps": "*", "role": "owner"}]})"),
              HasSubstr("role 'owner' is not read, write or admin"));
  EXPECT_THAT(reason(R"({"grants": [{"identity": "a", "role": "read"}]})"), HasSubstr("needs identity, maps and role"));
}

}  // namespace
}  // namespace tether::auth
